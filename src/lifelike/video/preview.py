"""Preview of a performance capture: performer frame | animated rig (expression and head turn),
as a contact sheet (PNG).

Frames of the shared clip must carry its author's credit (CC BY 2.0): :data:`SHARED_CLIP_CREDIT`
is printed under the sheet whenever ``credit`` is given (the CLI passes it for that clip; a user's
own video needs none).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lifelike.io.atomic import atomic_path
from lifelike.video.livelink import head_angles
from lifelike.video.render import YUP_FLIP, framing, render_frontal

__all__ = ["performance_sheet", "SHARED_CLIP_CREDIT"]

SHARED_CLIP_CREDIT = 'Video: Aaron "tango" Tang, CC BY 2.0 (openmpf test data)'

def performance_sheet(path: str | os.PathLike, frames, performance, rig, *, yup: bool | None = None, count: int = 6,
                      credit: str | None = None, rows: np.ndarray | None = None, head: bool = True) -> Path:
    """Save a sheet of ``count`` moments: the performer's frame above the rig posed by the weights.

    Parameters
    ----------
    path : str or Path
        PNG to write (atomically).
    frames : VideoFrames
        The performer's video (rows of ``performance`` index it by file frame index).
    performance : Performance
    rig : Rig or Template
    yup : bool, optional
        Rig orientation (default: True for a ``Template``).
    count : int
        How many moments (the frames where the weights move most, spread in time).
    credit : str, optional
        A line printed under the sheet (e.g. :data:`SHARED_CLIP_CREDIT`).
    rows : (count,) int, optional
        Which rows of the performance to show instead.
    head : bool
        Turn the rig's head by the performance's head rotation (False: always frontal).
    """
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    yup = type(rig).__name__ == "Template" if yup is None else yup
    flip = np.ones(3) if yup else YUP_FLIP
    rest = rig.rest.vertices * flip
    deltas = np.asarray(rig.deltas, np.float64) * flip
    lm = getattr(rig, "landmarks", None)
    frame = framing(rest if lm is None else np.asarray(lm) * flip, 320, 320, fill=0.8 if lm is not None else 0.9)
    w = performance.weights
    centre = rest.mean(axis=0)
    if rows is None:
        activity = w.sum(axis=1)
        bins = np.array_split(np.arange(w.shape[0]), count)
        rows = np.array([b[np.argmax(activity[b])] for b in bins if b.size])
    position = {int(i): k for k, i in enumerate(frames.indices)}
    fig, axes = plt.subplots(2, len(rows), figsize=(2.2 * len(rows), 4.8), squeeze=False)
    for col, r in enumerate(rows):
        k = position.get(int(performance.indices[r]))
        axes[0, col].imshow(frames.pixels[k] if k is not None else np.zeros((2, 2, 3), np.uint8))
        top = np.argsort(-w[r])[:2]
        label = ", ".join(f"{performance.names[j]} {w[r, j]:.2f}" for j in top if w[r, j] > 0.05)
        yaw, pitch = np.degrees(head_angles(performance.head_rotations[r : r + 1])[0, :2])
        axes[0, col].set_title(f"t={performance.times[r]:.2f}s yaw {yaw:.0f} pitch {pitch:.0f}", fontsize=6)
        pose = rest + np.tensordot(w[r], deltas, axes=1)
        if head:  # the head turns as the performer's does (image-space rotation in the Y-up frame)
            turn = YUP_FLIP[:, None] * performance.head_rotations[r] * YUP_FLIP[None, :]
            pose = (pose - centre) @ turn.T + centre
        axes[1, col].imshow(render_frontal(pose, rig.rest.triangles, frame))
        axes[1, col].set_title(label or "neutral", fontsize=6)
        for a in axes[:, col]:
            a.axis("off")
    if credit:
        fig.text(0.5, 0.01, credit, ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04 if credit else 0, 1, 1))
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
