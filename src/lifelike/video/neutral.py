"""Neutral-frame selection and rejection of "overreacted" frames (thesis 4.4, Algorithm 3 step 2).

Each frame's 2D landmarks are compared with a 3D rest shape by Procrustes analysis. The thesis
aligns against "a 2D model extracted from S_S(0)"; a fixed 2D model confuses head rotation with
expression, so we fit the best *scaled-orthographic view* of the 3D rest shape per frame
(:func:`~lifelike.video.procrustes.weak_perspective_fit`): only what no rigid view explains,
i.e. the non-rigid deformation (plus the constant identity difference to a template), remains.
The threshold is robust, ``median + k * 1.4826 * MAD`` of the errors, and the reference frame is the
lowest-error frame among those kept.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lifelike.errors import VideoError
from lifelike.face.landmarks import IBUG68, N_LANDMARKS
from lifelike.video.factorization import factorize
from lifelike.video.procrustes import similarity_procrustes, weak_perspective_fit
from lifelike.video.tracking import Tracks

__all__ = ["NeutralSelection", "select_neutral", "rest_shape_from_landmarks"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class NeutralSelection:
    """Which frames are neutral enough for the rigid reconstruction.

    Attributes
    ----------
    errors : (f,) float64
        RMS Procrustes residual of each frame as a fraction of the rest shape's size; NaN where
        tracking was lost.
    threshold : float
        Frames with ``errors > threshold`` are overreacted.
    neutral : (f,) bool
        Tracked and not overreacted.
    reference : int
        Position (into the frame axis) of the reference frame: the lowest-error neutral frame
        among those whose landmarks all lie inside the image (if any do).
    rotations : (f, 3, 3) float64
        Head rotation of the rest shape that best explains each frame (NaN where lost).
    """

    errors: np.ndarray
    threshold: float
    neutral: np.ndarray
    reference: int
    rotations: np.ndarray

    @property
    def overreacted(self) -> np.ndarray:
        """``(f,) bool``: tracked frames above the threshold."""
        return np.isfinite(self.errors) & (self.errors > self.threshold)


def _landmarks_for(tracks: Tracks, rest_shape: np.ndarray) -> np.ndarray:
    m = tracks.points.shape[1]
    if rest_shape.shape[0] == m:
        return tracks.points
    if rest_shape.shape[0] == 68 and m == N_LANDMARKS:
        return tracks.points[:, IBUG68]
    raise ValueError(f"rest shape has {rest_shape.shape[0]} points; tracks have {m} (or give 68 iBUG points)")


def rest_shape_from_landmarks(tracks: Tracks, *, iterations: int = 3) -> np.ndarray:
    """The performer's own rest landmarks when no template is given: ``(m, 3) float64``.

    With the landmark model's 3D points (MediaPipe z), a generalised Procrustes median: every frame
    aligned by similarity to the current estimate, the per-point median, repeated. With 2D tracks
    only, a robust rigid factorisation (its depth sign is then arbitrary).
    """
    x = tracks.points[tracks.tracked]
    if np.isfinite(x[:, :, 2]).all():
        rest = x[0]
        for _ in range(iterations):
            rot, s, t = similarity_procrustes(rest, x)
            aligned = np.einsum("fmj,fji->fmi", x - t[:, None], rot) / s[:, None, None]
            rest = np.median(aligned, axis=0)
        return rest
    return factorize(x[:, :, :2], robust_iterations=iterations).shape


def select_neutral(tracks: Tracks, rest_shape: np.ndarray | None = None, *, k: float = 3.0,
                   min_margin: float = 0.15, refine: int = 2) -> NeutralSelection:
    """Find the neutral frames and the reference frame of a landmark sequence.

    Parameters
    ----------
    tracks : Tracks
        Landmarks per frame (only x, y are used).
    rest_shape : (m, 3) float, optional
        3D rest landmarks of the source model S_S(0): either one per tracked landmark, or the 68
        iBUG points (then the tracks' 478 MediaPipe points are reduced by
        :data:`lifelike.face.landmarks.IBUG68`). ``None``: the performer's own rigid shape
        (:func:`rest_shape_from_landmarks`).
    k : float
        Robust threshold ``median + k * 1.4826 * MAD``.
    min_margin : float
        The threshold is at least ``(1 + min_margin) * median``, so a clip with almost no
        expression change does not reject frames for landmark noise alone.
    refine : int
        Passes that replace the rest shape by the performer's own rigid landmark shape, factorised
        from the frames kept by the previous pass (aligned to the given rest shape, so its depth
        sign and size stay), and select again.

    Returns
    -------
    NeutralSelection

    Raises
    ------
    VideoError
        No frame is tracked.
    """
    if not tracks.tracked.any():
        raise VideoError("no frame has a tracked face; nothing to select a neutral frame from")
    rest = rest_shape_from_landmarks(tracks) if rest_shape is None else np.asarray(rest_shape, dtype=np.float64)
    x3 = _landmarks_for(tracks, rest)
    x = x3[:, :, :2]
    ok = tracks.tracked
    errors = np.full(tracks.n_frames, np.nan)
    rotations = np.full((tracks.n_frames, 3, 3), np.nan)
    for rpass in range(refine + 1):
        size = float(np.linalg.norm(np.ptp(rest, axis=0)))
        rot, s, _, rms = weak_perspective_fit(rest, x[ok])
        errors[ok] = rms / (s * size)
        rotations[ok] = rot
        e = errors[ok]
        med = float(np.median(e))
        mad = 1.4826 * float(np.median(np.abs(e - med)))
        threshold = max(med + k * mad, (1.0 + min_margin) * med)
        neutral = ok & (errors <= threshold)
        if rpass == refine or neutral.sum() < 3:
            break
        # The performer's own rigid shape from the frames kept so far replaces the template: the
        # identity difference, the same in every frame, no longer hides the expressions.
        own = rest_shape_from_landmarks(Tracks.from_points(x3[neutral]))
        rr, ss, tt = similarity_procrustes(own, rest[None])
        rest = ss[0] * own @ rr[0].T + tt[0]
    # The reference frame carries the face mask and the photo stages: prefer one showing the whole face.
    h, w = tracks.shape
    inside = neutral.copy()
    if h and w:
        xy = tracks.points[:, :, :2]
        with np.errstate(invalid="ignore"):
            inside &= ((xy >= 0) & (xy <= np.array([w - 1, h - 1]))).all(axis=(1, 2))
    pool = inside if inside.any() else neutral
    reference = int(np.nanargmin(np.where(pool, errors, np.nan)))
    logger.info("neutral frames: %d of %d tracked (threshold %.4f, median %.4f); reference frame %d",
                int(neutral.sum()), int(ok.sum()), threshold, med, reference)
    return NeutralSelection(errors=errors, threshold=threshold, neutral=neutral, reference=reference,
                            rotations=rotations)
