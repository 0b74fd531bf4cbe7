"""Reading a video into RGB frames (thesis 4.4: the monocular video input).

OpenCV's FFmpeg backend decodes the file. Phones store portrait clips as landscape pixels plus a
rotation flag; OpenCV 4.11 exposes it as ``CAP_PROP_ORIENTATION_META`` and rotates only when
``CAP_PROP_ORIENTATION_AUTO`` is set, which is backend dependent. We switch the automatic rotation
off and rotate ourselves by the flag, so the result is the same whichever backend decoded it
(checked on the shared clip, stored with a 90 degree flag: the manual rotation equals OpenCV's
automatic one pixel for pixel, see ``tests/video/test_reader.py``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lifelike.errors import InputFileError, LimitExceededError, UsageError, VideoError
from lifelike.types import Photo

__all__ = ["VideoFrames", "read_video", "MAX_FRAME_BYTES"]

logger = logging.getLogger(__name__)

#: Refuse to hold more decoded pixels than this (bytes of uint8 RGB); use ``step`` or a range.
MAX_FRAME_BYTES = 3 * 1024**3


@dataclass(frozen=True)
class VideoFrames:
    """Decoded frames of one video, upright.

    Attributes
    ----------
    pixels : (f, h, w, 3) uint8
        RGB frames after the rotation flag was applied.
    times : (f,) float64
        Presentation time of each frame in seconds from the start of the file.
    indices : (f,) int64
        Index of each frame in the file (0-based, before sub-sampling).
    fps : float
        Frame rate of the file (frames per second of the *file*, not of ``pixels``).
    rotation : int
        Clockwise rotation in degrees that was applied (0, 90, 180 or 270).
    path : str or None
        Where the frames came from.
    """

    pixels: np.ndarray
    times: np.ndarray
    indices: np.ndarray
    fps: float
    rotation: int = 0
    path: str | None = None

    @property
    def n_frames(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of every frame."""
        return int(self.pixels.shape[1]), int(self.pixels.shape[2])

    def photo(self, i: int) -> Photo:
        """Frame ``i`` as a :class:`~lifelike.types.Photo` (float32 RGB in [0, 1])."""
        h, w = self.shape
        name = f"{self.path or 'video'}#frame{int(self.indices[i])}"
        return Photo(pixels=self.pixels[i].astype(np.float32) / 255.0, path=name, original_size=(w, h))


def _rotate(frame: np.ndarray, rotation: int) -> np.ndarray:
    import cv2  # noqa: PLC0415

    codes = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}
    return cv2.rotate(frame, codes[rotation]) if rotation in codes else frame


def _open_quietly(cv2, path: Path):
    """``cv2.VideoCapture`` of ``path`` without the lines OpenCV and FFmpeg print on a file they
    cannot open (``[ WARN:0@0.4] global cap.cpp:215 open VIDEOIO(FFMPEG) ...``, ``moov atom not
    found``): OpenCV's log level is lowered and native stderr is pointed at /dev/null around the
    open only, both restored after; the caller reports the failure in one line."""
    from lifelike.face.landmarks import _native_stderr_silenced  # noqa: PLC0415

    level = cv2.getLogLevel()
    cv2.setLogLevel(0)  # LOG_LEVEL_SILENT
    try:
        with _native_stderr_silenced():
            return cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    finally:
        cv2.setLogLevel(level)


def read_video(
    path,
    *,
    step: int = 1,
    start: float | None = None,
    end: float | None = None,
    max_bytes: int = MAX_FRAME_BYTES,
) -> VideoFrames:
    """Decode a video file into upright RGB frames.

    Parameters
    ----------
    path : str or Path
        The video file (anything FFmpeg reads: mp4, mov, avi, webm...).
    step : int, optional
        Keep every ``step``-th frame (1 = all).
    start, end : float, optional
        Time range in seconds; frames with ``start <= t < end`` are kept.
    max_bytes : int, optional
        Refuse to decode more than this many bytes of pixels (:data:`MAX_FRAME_BYTES`).

    Returns
    -------
    VideoFrames

    Raises
    ------
    InputFileError
        The path does not exist or is a folder.
    VideoError
        The file cannot be decoded, or no frame lies in the time range.
    UsageError
        ``step < 1`` or ``end <= start``.
    LimitExceededError
        The selected frames would take more than ``max_bytes``.
    """
    import cv2  # noqa: PLC0415

    path = Path(path)
    if step < 1:
        raise UsageError(f"step must be at least 1 (got {step})", parameters=("step",))
    if start is not None and end is not None and end <= start:
        raise UsageError(f"the time range is empty: end {end} s <= start {start} s")
    if not path.exists():
        raise InputFileError(f"{path}: no such file; check the path of the video")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder; give a video file")
    cap = _open_quietly(cv2, path)
    try:
        if not cap.isOpened():
            raise VideoError(f"{path}: cannot be decoded as a video; use an mp4/mov/avi/webm file")
        cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
        rotation = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META) or 0)) % 360
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        if not np.isfinite(fps) or fps <= 0:
            fps = 30.0
            logger.warning("%s: no frame rate in the file; assuming 30 frames/s", path)
        frames, times, indices, index = _decode(cv2, cap, path, fps, rotation, step, start, end, max_bytes)
    finally:
        cap.release()
    if not frames:
        if index < 0:
            raise VideoError(f"{path}: no frame can be decoded; the file is not a readable video")
        raise VideoError(f"{path}: no frame in the time range [{start}, {end}) s; the video has {index + 1} frames")
    logger.info("%s: %d of %d frames read (step %d, rotation %d)", path, len(frames), index + 1, step, rotation)
    return VideoFrames(
        pixels=np.stack(frames),
        times=np.asarray(times, dtype=np.float64),
        indices=np.asarray(indices, dtype=np.int64),
        fps=fps,
        rotation=rotation,
        path=str(path),
    )


def _decode(cv2, cap, path: Path, fps: float, rotation: int, step: int, start, end, max_bytes: int):
    """The frames of ``cap`` in ``[start, end)``, every ``step``-th, upright RGB: ``(frames, times,
    indices, last index read)``; raises LimitExceededError past ``max_bytes`` of pixels."""
    frames, times, indices = [], [], []
    index, total = -1, 0
    while True:
        if not cap.grab():
            break
        index += 1
        t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        if not np.isfinite(t) or t <= 0 and index > 0:
            t = index / fps
        if end is not None and t >= end:
            break
        if (start is not None and t < start) or index % step:
            continue
        ok, bgr = cap.retrieve()
        if not ok or bgr is None:
            logger.warning("%s: frame %d cannot be decoded; skipped", path, index)
            continue
        rgb = _rotate(bgr, rotation)[:, :, ::-1]
        total += rgb.nbytes
        if total > max_bytes:
            raise LimitExceededError(
                f"{path}: the selected frames need more than {max_bytes / 1024**3:.1f} GB; "
                "use step, start or end to take fewer frames",
                parameters=("step", "start", "end"),
            )
        frames.append(np.ascontiguousarray(rgb))
        times.append(t)
        indices.append(index)
    return frames, times, indices, index
