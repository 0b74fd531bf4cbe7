"""Epic Live Link Face CSV: per-frame ARKit weights and head rotation, as animation tools read it.

Header (the app's export): ``Timecode,BlendShapeCount,`` the 52 ARKit names in the app's
PascalCase order (``EyeBlinkLeft ... TongueOut``), then ``HeadYaw,HeadPitch,HeadRoll,
LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll``; ``BlendShapeCount``
is 61. Timecode is ``HH:MM:SS:FF.mmm`` (frame number within the second at the clip's rate, then a
sub-frame fraction). Head angles are written in radians in the export frame (Y up, face toward +Z):
yaw about Y, pitch about X, roll about Z. Eye rotations are written as 0 (gaze is carried by the
eyeLook* weights). Rig channels with other names are not written; ARKit channels the rig lacks are 0.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.io.atomic import atomic_write_text

__all__ = ["LIVE_LINK_NAMES", "LIVE_LINK_HEADER", "write_live_link_csv", "head_angles"]

#: The 52 ARKit blendshapes in Live Link Face's column order and spelling.
LIVE_LINK_NAMES = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft", "EyeSquintLeft",
    "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight", "EyeLookOutRight", "EyeLookUpRight",
    "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight", "JawLeft", "JawOpen", "MouthClose",
    "MouthFunnel", "MouthPucker", "MouthRight", "MouthLeft", "MouthSmileLeft", "MouthSmileRight",
    "MouthFrownLeft", "MouthFrownRight", "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft",
    "MouthStretchRight", "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper",
    "MouthPressLeft", "MouthPressRight", "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft",
    "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight",
    "CheekPuff", "CheekSquintLeft", "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut",
)
_ROTATIONS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
              "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
LIVE_LINK_HEADER = ("Timecode", "BlendShapeCount") + LIVE_LINK_NAMES + _ROTATIONS


def head_angles(rotations: np.ndarray) -> np.ndarray:
    """``(f, 3)`` yaw, pitch, roll (radians, export frame) of image-space head rotations ``(f, 3, 3)``."""
    c = np.diag([1.0, -1.0, -1.0])  # image space -> export space (a proper rotation)
    export = c @ np.asarray(rotations, np.float64) @ c
    return Rotation.from_matrix(export).as_euler("YXZ")


def _timecode(t: float, fps: float) -> str:
    h, rem = divmod(max(t, 0.0), 3600.0)
    m, sec = divmod(rem, 60.0)
    whole = int(sec)
    frame = (sec - whole) * fps
    return f"{int(h):02d}:{int(m):02d}:{whole:02d}:{int(frame):02d}.{int(round((frame - int(frame)) * 1000)) % 1000:03d}"


def write_live_link_csv(path: str | os.PathLike, performance, *, fps: float | None = None) -> Path:
    """Write a :class:`~lifelike.video.performance.Performance` as a Live Link Face CSV (atomically).

    Parameters
    ----------
    path : str or Path
    performance : Performance
        Rig channel names are matched to ARKit names case-insensitively (``mouthSmileLeft`` ->
        ``MouthSmileLeft``; ``_L``/``_R`` suffixes are read as Left/Right).
    fps : float, optional
        Frame rate for the timecode's frame field (default: from the frame times).
    """
    names = [str(n) for n in performance.names]
    canon = {n.lower(): i for i, n in enumerate(LIVE_LINK_NAMES)}
    cols = np.full(len(names), -1)
    for j, n in enumerate(names):
        key = n.lower()
        key = key[:-2] + "left" if key.endswith("_l") else key[:-2] + "right" if key.endswith("_r") else key
        cols[j] = canon.get(key, -1)
    f = performance.weights.shape[0]
    table = np.zeros((f, len(LIVE_LINK_NAMES)))
    for j in np.flatnonzero(cols >= 0):
        table[:, cols[j]] = performance.weights[:, j]
    angles = head_angles(performance.head_rotations) if f else np.zeros((0, 3))
    times = np.asarray(performance.times, np.float64)
    if fps is None:
        fps = float(1.0 / np.median(np.diff(times))) if f > 1 and np.all(np.diff(times) > 0) else 30.0
    lines = [",".join(LIVE_LINK_HEADER)]
    for i in range(f):
        values = [f"{x:.6f}" for x in table[i]] + [f"{x:.6f}" for x in angles[i]] + ["0.000000"] * 6
        lines.append(",".join([_timecode(times[i], fps), str(len(LIVE_LINK_NAMES) + len(_ROTATIONS))] + values))
    path = Path(path)
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
