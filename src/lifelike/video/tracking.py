"""Per-frame face landmarks of a video (Algorithm 3, first step: "Obtain facial landmarks").

Photos and videos share one detector, :class:`lifelike.face.landmarks.FaceFinder` (its graphs
kept open for the whole clip: ~10 ms a frame instead of the ~0.5 s of building them per call).
The face to follow is chosen once, in the first frame where faces are found (``face``: by
decreasing size, 0 = the largest, as ``lifelike reconstruct --face``), and then *followed*:

1. **region**: the previous frame's landmark box, enlarged, is cropped and the one-face mesh runs
   there (a small face fills the crop: the photo path's upscaling of small faces, and no other
   face can be taken for it);
2. **optical flow** when the detector misses it there (motion blur, a hand, a turn): pyramidal
   Lucas-Kanade moves the previous landmarks (forward-backward checked), a similarity fitted to
   the points that agree moves the whole set, and the region step is tried once more around it;
   the flowed landmarks themselves are used for at most ``max_gap`` frames in a row;
3. **search**: when the face is lost, the whole frame is searched (the mesh on the full frame, then
   the full-range detector on tiles, as for a photo) and the face most like the last one in
   position and size is taken back, as a new *segment* when more than ``max_gap`` frames passed.
   Once it is lost for longer than that (or before the first face), only every ``search_stride``-th
   frame is searched, and a face found there is followed *backwards* by the region step through
   the frames skipped since the previous search: a frame without a face costs a detector run, a
   frame with one a mesh run, so the skipped frames are found at the price of the frames shown.

Coordinates are those of ``detect_landmarks`` (pixel centres at integers, z scaled by the
width), and faces cut by the border or too small are refused by the same limits.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lifelike.errors import UsageError, VideoError
from lifelike.face import landmarks as _lm
from lifelike.face.landmarks import _points_box as _box
from lifelike.video.reader import VideoFrames

__all__ = ["Tracks", "track_landmarks", "LOST", "DETECTED", "REGION", "FLOW"]

#: :attr:`Tracks.source` codes: how each frame's landmarks were found.
LOST, DETECTED, REGION, FLOW = 0, 1, 2, 3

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
    source : (f,) int8 or None
        How each frame's landmarks were found: :data:`LOST`, :data:`DETECTED` (search of the whole
        frame), :data:`REGION` (the mesh around the previous landmarks) or :data:`FLOW` (previous
        landmarks moved by optical flow). ``None``: not recorded (synthetic tracks).
    """

    points: np.ndarray
    tracked: np.ndarray
    times: np.ndarray
    indices: np.ndarray
    shape: tuple[int, int] = (0, 0)
    segment: np.ndarray | None = None
    source: np.ndarray | None = None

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
        source = None if self.source is None else np.where(keep, self.source, LOST).astype(np.int8)
        return Tracks(points=points, tracked=self.tracked & keep, times=self.times, indices=self.indices,
                      shape=self.shape, segment=seg, source=source)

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


def _likeness(a: np.ndarray, b: np.ndarray) -> float:
    """How unlike box ``a`` is box ``b`` in position and size (0 = the same): centre distance in
    units of ``b``'s diagonal plus the absolute log ratio of the diagonals."""
    da, db = np.linalg.norm(a[2:] - a[:2]), max(float(np.linalg.norm(b[2:] - b[:2])), 1e-9)
    return float(np.linalg.norm((a[:2] + a[2:] - b[:2] - b[2:]) / 2) / db + abs(np.log(max(da, 1e-9) / db)))


def _flow(previous: np.ndarray, current: np.ndarray, points: np.ndarray, min_agree: float = 0.5):
    """The landmarks ``points (m, 3)`` of grey frame ``previous`` moved to grey frame ``current``:
    pyramidal Lucas-Kanade per point, forward-backward error < 1 px, a RANSAC similarity fitted
    to the points that pass and applied to all (z scaled with it). ``None`` when fewer than
    ``min_agree`` of them pass or the similarity fails."""
    import cv2  # noqa: PLC0415

    p0 = points[:, :2].astype(np.float32).reshape(-1, 1, 2)
    size = float(np.ptp(points[:, 0]))
    win = int(np.clip(size / 8, 9, 31)) | 1
    options = dict(winSize=(win, win), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(previous, current, p0, None, **options)
    if p1 is None:
        return None
    back, st2, _ = cv2.calcOpticalFlowPyrLK(current, previous, p1, None, **options)
    good = (st1[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm((back - p0)[:, 0], axis=1) < 1.0)
    if good.mean() < min_agree:
        return None
    matrix, inliers = cv2.estimateAffinePartial2D(p0[good], p1[good], method=cv2.RANSAC,
                                                  ransacReprojThreshold=max(1.0, size / 100))
    if matrix is None or inliers is None or inliers.sum() < min_agree * good.sum():
        return None
    moved = points.copy()
    moved[:, :2] = points[:, :2] @ matrix[:, :2].T + matrix[:, 2]
    moved[:, 2] = points[:, 2] * np.sqrt(abs(np.linalg.det(matrix[:, :2])))
    return moved


def track_landmarks(frames: VideoFrames, *, face: int = 0, min_confidence: float = 0.5, max_faces: int = 8,
                    max_gap: int = 5, min_overlap: float = 0.3, flow: bool = True, follow: bool = True,
                    search_every: int = 5, search_stride: int = 3) -> Tracks:
    """Track the 478 MediaPipe landmarks of one face through the frames (see the module docstring).

    Parameters
    ----------
    frames : VideoFrames
        Decoded frames (:func:`lifelike.video.read_video`).
    face : int, optional
        Which face to follow, chosen in the first searched frame with a face (every
        ``search_stride``-th until one is found), by decreasing size (0 = the largest); kept
        afterwards by position and size, not by rank.
    min_confidence : float, optional
        Detection confidence below which the detector reports no face.
    max_faces : int
        Faces looked for when the whole frame is searched.
    max_gap : int
        Frames the face may be missed (or only flowed) before it counts as lost; a face taken back
        after a longer loss starts a new segment.
    min_overlap : float
        A face continues the followed one when their boxes overlap by this IoU (or are close at a
        similar size, for fast motion).
    flow : bool
        Optical flow as the fallback (off: frames the detector misses are lost).
    follow : bool
        Region tracking (off: every frame is searched on its own, as for independent images;
        the rig's renderings are measured this way).
    search_every : int
        While the face is not followed, every ``search_every``-th frame (every third of that after
        30 frames without it) is searched with the full-range detector on tiles, if the followed
        face was small (narrower than a quarter of the frame) or none was found yet; the others by
        the mesh and one detector run on the whole frame (after a small face, by that detector
        run alone: the whole-frame mesh's short-range detector does not see such a face).
    search_stride : int
        While the face is lost for more than ``max_gap`` frames (or none was found yet), only every
        ``search_stride``-th frame is searched; the frames skipped before a face is found are then
        followed back from it (the region step), so they are found as if each had been searched.
        1 = every frame searched (``follow=False`` searches every frame regardless).

    Returns
    -------
    Tracks
        ``points`` NaN and ``tracked`` False in frames without the face; ``source`` says how each
        frame's landmarks were found. Later stages skip lost frames.

    Raises
    ------
    VideoError
        No frame has a usable face.
    UsageError
        ``face`` is negative, or larger than the number of faces in the first frame with faces.
    """
    import cv2  # noqa: PLC0415

    if face < 0:
        raise UsageError(f"face must be 0 or more (got {face})", parameters=("face",))
    if search_stride < 1:
        raise UsageError(f"search_stride must be 1 or more (got {search_stride})", parameters=("search_stride",))
    f = frames.n_frames
    points = np.full((f, _lm.N_LANDMARKS, 3), np.nan)
    segment = np.full(f, -1, np.int64)
    source = np.zeros(f, np.int8)
    name = frames.path or "the video"
    with _lm.FaceFinder(max_faces=max_faces, min_confidence=min_confidence) as finder:
        follower = _Follower(finder, frames, face=face, max_gap=max_gap, min_overlap=min_overlap, flow=flow,
                             follow=follow, search_every=search_every, search_stride=search_stride)
        grey_prev = None
        for i in range(f):
            grey = cv2.cvtColor(frames.pixels[i], cv2.COLOR_RGB2GRAY) if flow and follow else None
            for j, found, label, how in follower.step(i, grey, grey_prev):
                points[j], segment[j], source[j] = found, label, how
            grey_prev = grey
    tracked = segment >= 0
    if not tracked.any():
        raise VideoError(f"{name}: no face found in any of its {f} frames; use a video where the face is clearly visible")
    _log_tracks(name, frames.indices, tracked, source, follower.segments, max_gap)
    return Tracks(points=points, tracked=tracked, times=frames.times.copy(), indices=frames.indices.copy(),
                  shape=frames.shape, segment=segment, source=source)


class _Follower:
    """The state of :func:`track_landmarks` between frames: the face followed (its last landmarks
    and frame), the segments so far, and how many frames in a row only flow found it."""

    def __init__(self, finder, frames: VideoFrames, *, face, max_gap, min_overlap, flow, follow, search_every,
                 search_stride):
        self.finder, self.frames, self.shape = finder, frames, frames.shape
        self.face, self.max_gap, self.min_overlap = face, max_gap, min_overlap
        self.flow, self.follow, self.search_every = flow, follow, search_every
        self.stride = search_stride if follow else 1
        self.last, self.last_frame, self.segments, self.flowed, self.searches = None, -10**9, 0, 0, 0
        self.searched_frame = -10**9  # the last frame searched

    def step(self, i: int, grey, grey_prev) -> list:
        """``[(frame, points, segment, source), ...]`` found at frame ``i``: frame ``i`` itself and,
        when the face is taken back after skipped frames, those of them followed back from it."""
        image = self.frames.pixels[i]
        found, how = None, LOST
        recent = self.last is not None and i - self.last_frame <= self.max_gap
        if self.follow and recent:
            found, how = self._followed(i, image, grey, grey_prev)
        if found is None and not recent and i - self.searched_frame < self.stride and i < self.frames.n_frames - 1:
            return []  # cold: skipped, followed back if the face is found at a later search
        skipped_from = i
        if found is None:
            skipped_from = i if recent else self.searched_frame + 1
            self.searched_frame = i
            found, how = self._searched(i, image, recent), DETECTED
            if found is None:
                return []
        if not recent:
            self.segments += 1
        self.flowed = self.flowed + 1 if how == FLOW else 0
        back = self._followed_back(i, found, max(skipped_from, self.last_frame + 1, 0))
        self.last, self.last_frame = found, i
        return [(j, p, self.segments - 1, REGION) for j, p in back] + [(i, found, self.segments - 1, how)]

    def _followed_back(self, i: int, found, stop: int) -> list:
        """The region step from the face ``found`` in frame ``i`` back through frames ``i - 1`` ..
        ``stop`` (skipped by the cold search), until it misses: ``[(frame, points), ...]`` in order."""
        back = []
        for j in range(i - 1, stop - 1, -1):
            box = _box(found)
            found = self._continuing(self._usable(self.finder.in_region(self.frames.pixels[j], box)), box)
            if found is None:
                break
            back.append((j, found))
        return back[::-1]

    def _usable(self, candidates):
        return [p for p in candidates if _usable(p, self.shape)]

    def _continuing(self, candidates, box):
        scores = [_continues(_box(p), box, self.min_overlap) for p in candidates]
        k = int(np.argmax(scores)) if scores else -1
        return candidates[k] if k >= 0 and scores[k] >= self.min_overlap else None

    def _followed(self, i, image, grey, grey_prev):
        """The region step around the last landmarks, then optical flow (module docstring, 1-2)."""
        last = self.last
        found = self._continuing(self._usable(self.finder.in_region(image, _box(last))), _box(last))
        if found is None and self.flow and grey_prev is not None and self.last_frame == i - 1:
            moved = _flow(grey_prev, grey, last)
            if moved is not None:
                found = self._continuing(self._usable(self.finder.in_region(image, _box(moved))), _box(moved))
                if found is None and self.flowed < self.max_gap and _usable(moved, self.shape):
                    return moved, FLOW
        return found, REGION

    def _searched(self, i, image, recent):
        """The whole frame searched (module docstring, 3): the face asked for in the first frame
        with faces, afterwards the one continuing or most like the last."""
        height, width = self.shape
        last = self.last
        # the tiled search (small faces) costs ~30 detector runs on a frame without a face:
        # only while no face or a small one was followed, every ``search_every``-th search
        # (3x as seldom after 30 frames without the face); the others look at the whole frame
        small = last is None or float(np.ptp(last[:468, 0])) < min(height, width) / 4
        every = self.search_every * (3 if i - self.last_frame > 30 else 1)
        tiles = (1, 2, 3, 4) if small and self.searches % every == 0 else (1,)
        self.searches += 1
        if small and last is not None:  # below the whole-frame mesh's own short-range detector: skip it
            candidates = self._usable(self.finder.on_detections(image, tiles))
        else:
            candidates = self._usable(self.finder.find(image, tiles, every=last is None))
        if candidates and last is None:
            candidates.sort(key=_lm._box_area, reverse=True)
            if self.face >= len(candidates):
                raise UsageError(f"{self.frames.path or 'the video'}: face {self.face} asked for, but the first "
                                 f"frame with faces (file frame {int(self.frames.indices[i])}) shows "
                                 f"{len(candidates)} (0..{len(candidates) - 1})", parameters=("face",))
            return candidates[self.face]
        if candidates and recent:
            return self._continuing(candidates, _box(last))
        if candidates:  # taken back after a long loss: the face most like the last one
            return min(candidates, key=lambda p: _likeness(_box(p), _box(last)))
        return None


def _log_tracks(name, indices, tracked, source, segments, max_gap) -> None:
    counts = {label: int((source == code).sum()) for label, code in
              (("detected", DETECTED), ("region", REGION), ("flow", FLOW))}
    f = tracked.size
    logger.info("%s: face found in %d of %d frames (%s)", name, int(tracked.sum()), f,
                ", ".join(f"{v} {k}" for k, v in counts.items()))
    if not tracked.all():
        lost = indices[~tracked]
        logger.warning("%s: face lost in %d of %d frames (file frames %s); they are skipped",
                       name, lost.size, f, ", ".join(map(str, lost[:20])) + (" ..." if lost.size > 20 else ""))
    if segments > 1:
        logger.info("%s: %d face segments (the face was taken back after a loss of more than %d frames)",
                    name, segments, max_gap)
