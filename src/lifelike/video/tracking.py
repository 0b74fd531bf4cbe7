"""Per-frame face landmarks of a video (Algorithm 3, first step: "Obtain facial landmarks").

:func:`lifelike.face.landmarks.detect_landmarks` builds a fresh MediaPipe graph and runs a second
detector for its confidence on every call, which is right for one photo and about ten times too
slow for video. Here one MediaPipe face-mesh graph is kept open for the whole clip in its streaming
mode, where each frame's landmarks seed the next frame's crop; measured on the shared 640x480 clip
(150 frames, one core): 209 frames/s streaming vs 151 frames/s per-image, and the
per-image function call about 15 frames/s. The coordinates are converted exactly as
``detect_landmarks`` does (pixel centres at integers, z scaled by the width), and frames whose
face is cut by the border or too small are refused by the same limits.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lifelike.errors import VideoError
from lifelike.face import landmarks as _lm
from lifelike.video.reader import VideoFrames

__all__ = ["Tracks", "track_landmarks"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Tracks:
    """Landmark tracks of one face through a video.

    Attributes
    ----------
    points : (f, m, 3) float64
        Landmarks per frame in image space (m = 478 for MediaPipe); NaN in frames not tracked.
        Synthetic tracks may hold NaN in z (2D only).
    tracked : (f,) bool
        Whether the face was found in each frame.
    times : (f,) float64
        Time of each frame in seconds.
    indices : (f,) int64
        Index of each frame in the video file.
    shape : (int, int)
        ``(height, width)`` of the frames.
    segment : (f,) int64 or None
        Continuous-track label of each frame (-1 where lost): frames with one label show the same
        face. ``None`` = one segment.
    """

    points: np.ndarray
    tracked: np.ndarray
    times: np.ndarray
    indices: np.ndarray
    shape: tuple[int, int] = (0, 0)
    segment: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.points.shape[0])

    @property
    def lost(self) -> np.ndarray:
        """``(k,) int64`` positions (into the frame axis) of the frames where tracking was lost."""
        return np.flatnonzero(~self.tracked)

    def segment_mask(self, which: int | None = None) -> np.ndarray:
        """``(f,) bool`` frames of segment ``which`` (default: the one with the most frames)."""
        if self.segment is None:
            return self.tracked.copy()
        if which is None:
            labels, counts = np.unique(self.segment[self.segment >= 0], return_counts=True)
            which = int(labels[np.argmax(counts)])
        return self.segment == which

    def restricted(self, keep: np.ndarray) -> "Tracks":
        """The same tracks with frames outside ``keep (f,) bool`` marked lost."""
        points = np.where(keep[:, None, None], self.points, np.nan)
        seg = None if self.segment is None else np.where(keep, self.segment, -1)
        return Tracks(points=points, tracked=self.tracked & keep, times=self.times, indices=self.indices,
                      shape=self.shape, segment=seg)

    @classmethod
    def from_points(cls, points: np.ndarray, times: np.ndarray | None = None, shape=(0, 0)) -> "Tracks":
        """Tracks from an array ``(f, m, 2|3)``; frames with any NaN in x or y count as lost."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 3 or points.shape[2] not in (2, 3):
            raise ValueError(f"points must be (f, m, 2|3), got {points.shape}")
        if points.shape[2] == 2:
            points = np.concatenate([points, np.full(points.shape[:2] + (1,), np.nan)], axis=2)
        f = points.shape[0]
        tracked = np.isfinite(points[:, :, :2]).all(axis=(1, 2))
        times = np.arange(f, dtype=np.float64) if times is None else np.asarray(times, dtype=np.float64)
        return cls(points=points, tracked=tracked, times=times, indices=np.arange(f, dtype=np.int64), shape=shape)


def _usable(points: np.ndarray, shape: tuple[int, int]) -> bool:
    height, width = shape
    outside = (points[:, 0] < -0.5) | (points[:, 0] > width - 0.5) | (points[:, 1] < -0.5) | (points[:, 1] > height - 0.5)
    return outside.mean() <= _lm.MAX_OUTSIDE_FRACTION and float(np.ptp(points[:468, 0])) >= _lm.MIN_FACE_PIXELS


def _box(points: np.ndarray) -> np.ndarray:
    return np.concatenate([points[:, :2].min(axis=0), points[:, :2].max(axis=0)])


def _continues(a: np.ndarray, b: np.ndarray, min_overlap: float) -> float:
    """How well box ``a`` continues box ``b``: their IoU, or ``min_overlap`` when the centres are
    closer than a third of the box diagonal at a similar size (fast motion between sampled frames)."""
    inter = np.prod(np.clip(np.minimum(a[2:], b[2:]) - np.maximum(a[:2], b[:2]), 0, None))
    area_a, area_b = np.prod(a[2:] - a[:2]), np.prod(b[2:] - b[:2])
    union = area_a + area_b - inter
    iou = float(inter / union) if union > 0 else 0.0
    near = np.linalg.norm((a[:2] + a[2:] - b[:2] - b[2:]) / 2) < np.linalg.norm(b[2:] - b[:2]) / 3
    similar = 0.6 < area_a / max(area_b, 1e-9) < 1.6
    return max(iou, min_overlap if near and similar else 0.0)


def track_landmarks(frames: VideoFrames, *, streaming: bool = False, min_confidence: float = 0.5,
                    max_faces: int = 3, max_gap: int = 5, min_overlap: float = 0.3) -> Tracks:
    """Track the 478 MediaPipe landmarks of one face through the frames.

    A clip may show several people (the shared one pans between three). Each frame's faces are
    detected; the face that overlaps the previous frame's face (box IoU >= ``min_overlap``, or a
    close centre at a similar size; at most ``max_gap`` frames back) continues the track, otherwise the largest face starts a new
    *segment*. Later stages work on one segment (:meth:`Tracks.segment_mask`), i.e. one person.

    Parameters
    ----------
    frames : VideoFrames
        Decoded frames (:func:`lifelike.video.read_video`).
    streaming : bool, optional
        MediaPipe's streaming mode (previous landmarks seed the next crop). Off by default: on the
        shared clip it lost more frames (98 vs 109 of 171 at step 3).
    min_confidence : float, optional
        Detection (and tracking) confidence below which a frame counts as lost.
    max_faces : int
        Faces looked for per frame.
    max_gap, min_overlap :
        Continuity rule of a segment (see above).

    Returns
    -------
    Tracks
        ``points`` NaN and ``tracked`` False in frames where no usable face was found; those frames
        are reported in the log and skipped by every later stage.

    Raises
    ------
    VideoError
        No frame has a usable face.
    """
    mp = _lm._quiet_mediapipe()
    f = frames.n_frames
    height, width = frames.shape
    points = np.full((f, _lm.N_LANDMARKS, 3), np.nan)
    segment = np.full(f, -1, np.int64)
    last_box, last_frame, n_seg = None, -10**9, 0
    # silenced before the graph is built: its calculators open (and TFLite announces its XNNPACK
    # delegate on stderr) on the graph's own threads, sometimes before the first frame
    with _lm._native_stderr_silenced(), mp.solutions.face_mesh.FaceMesh(
        static_image_mode=not streaming,
        max_num_faces=max_faces,
        refine_landmarks=True,
        min_detection_confidence=min_confidence,
        min_tracking_confidence=min_confidence,
    ) as mesh:
        for i in range(f):
            result = mesh.process(frames.pixels[i])
            faces = []
            for face in result.multi_face_landmarks or []:
                p = np.array([(q.x, q.y, q.z) for q in face.landmark], dtype=np.float64)
                p[:, 0] = p[:, 0] * width - 0.5
                p[:, 1] = p[:, 1] * height - 0.5
                p[:, 2] = p[:, 2] * width
                if _usable(p, (height, width)):
                    faces.append(p)
            if not faces:
                continue
            boxes = [_box(p) for p in faces]
            best, overlap = 0, 0.0
            if last_box is not None and i - last_frame <= max_gap:
                ious = [_continues(b, last_box, min_overlap) for b in boxes]
                best, overlap = int(np.argmax(ious)), max(ious)
            if overlap < min_overlap:
                best = int(np.argmax([np.prod(b[2:] - b[:2]) for b in boxes]))
                n_seg += 1
            points[i] = faces[best]
            segment[i] = n_seg - 1
            last_box, last_frame = boxes[best], i
    tracked = segment >= 0
    name = frames.path or "the video"
    if not tracked.any():
        raise VideoError(f"{name}: no face found in any of its {f} frames; use a video where the face is clearly visible")
    if not tracked.all():
        lost = frames.indices[~tracked]
        logger.warning("%s: face lost in %d of %d frames (file frames %s); they are skipped",
                       name, lost.size, f, ", ".join(map(str, lost[:20])) + (" ..." if lost.size > 20 else ""))
    if n_seg > 1:
        logger.info("%s: %d face segments (a new one after each cut, pan to another face or long loss)", name, n_seg)
    return Tracks(points=points, tracked=tracked, times=frames.times.copy(), indices=frames.indices.copy(),
                  shape=(height, width), segment=segment)
