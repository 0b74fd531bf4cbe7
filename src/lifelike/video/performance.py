"""Performance capture: a performer's video drives a target rig (thesis 4.7, Fig. 4.6).

Per frame, the performer's 478 landmarks (3D, image space) are rigidly aligned to their neutral
frame (similarity Procrustes, Huber-reweighted so the moving mouth and brows do not tilt the head);
what remains is the expression ``d_t = aligned_t - neutral`` (478 x 3). It is carried to the
target rig by the similarity between the performer's neutral landmarks and the same landmarks on
the rig (found by rendering the rig's rest mesh and running the same detector, as the rig stage
does for templates), and solved for the rig's blendshape weights: the rig's own landmark response
per blendshape ``A (478*3 x K)``, by bounded least squares over all frames with a temporal
smoothness term (:func:`~lifelike.video.weights.solve_weights`).

Both the basis and the detector's non-rigid response to head rotation are *measured* on
renderings of the rig (:mod:`lifelike.video.calibration`): under 10 degrees of yaw a neutral
face's brow landmarks move as much as a brow raise does, so the solve whitens the displacements
by that "pose noise" (a generalised least squares) instead of reading a head turn as a frown.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lifelike.errors import VideoError
from lifelike.video.calibration import RigLandmarks, align_to_neutral, calibration_poses, rig_arrays, rig_landmarks
from lifelike.video.neutral import select_neutral
from lifelike.video.posemodel import pose_noise_samples, pose_offsets, posed_basis
from lifelike.video.procrustes import similarity_procrustes, weak_perspective_fit
from lifelike.video.reader import VideoFrames
from lifelike.video.render import YUP_FLIP
from lifelike.video.smoothing import POSE_FILTER, WEIGHTS_FILTER, one_euro, smooth_rotations
from lifelike.video.tracking import FLOW, Tracks, track_landmarks
from lifelike.video.weights import mirror_pairs, solve_weights

# RigLandmarks, rig_landmarks, calibration_poses and align_to_neutral live in video.calibration
# and stay importable from here, where performance capture's users have always found them.
__all__ = ["Performance", "RigLandmarks", "rig_landmarks", "calibration_poses", "capture_performance", "solve_weights",
           "align_to_neutral", "fit_projected", "mirror_pairs"]

logger = logging.getLogger(__name__)

#: Data weight of a frame whose landmarks were only flowed (the last detected face moved by a 2D
#: similarity): its weights lean on its neighbours. 0 raised the shared clip's jawRight mean
#: 0.020 -> 0.029, 0.25 keeps it (0.020) and the neutral head turn's raw max 0.104 -> 0.095.
FLOW_WEIGHT = 0.25


@dataclass(frozen=True)
class Performance:
    """Blendshape weights of a target rig over time.

    Attributes
    ----------
    weights : (f, K) float64
        In [0, 1], one row per tracked frame.
    names : tuple of str
        The rig's ``K`` blendshape names.
    head_rotations : (f, 3, 3) float64
        Head rotation of each frame relative to the neutral frame, image space (x right, y down,
        z away from the camera).
    times : (f,) float64
        Seconds from the start of the video.
    indices : (f,) int64
        File frame index of each row.
    neutral_index : int
        File frame index of the performer's neutral frame.
    lost : (k,) int64
        File frame indices that were skipped (no face, another person's face, or a face no
        expression of the rig explains, e.g. covered by a hand).
    residual : (f,) float64
        RMS landmark residual of the fit per frame, as a fraction of the rig's face size.
    smoothed : bool
        Whether ``weights`` and ``head_rotations`` went through the one-euro filter
        (:mod:`lifelike.video.smoothing`); False: the per-frame solve's raw values.
    """

    weights: np.ndarray
    names: tuple[str, ...]
    head_rotations: np.ndarray
    times: np.ndarray
    indices: np.ndarray
    neutral_index: int
    lost: np.ndarray
    residual: np.ndarray
    smoothed: bool = False


def fit_projected(points2d: np.ndarray, neutral: np.ndarray, basis: np.ndarray, *, iterations: int = 4,
                  nuisance: np.ndarray | None = None, **solve_options):
    """Fit head pose and blendshape weights to 2D landmarks: ``x ~ s R[:2] (N + sum_k w_k B_k) + t``.

    Only the detector's x, y are used (its z is a guess that does not rotate rigidly with the
    head); the model is the performer's neutral ``N`` and the rig's basis ``B`` in one space.
    Alternates the scaled-orthographic pose of the current shape per frame
    (:func:`~lifelike.video.procrustes.weak_perspective_fit`) and the weights for that pose
    (:func:`solve_weights` with each frame's projected basis).

    Parameters
    ----------
    points2d : (f, m, 2) float
    neutral : (m, 3) float
    basis : (K, m, 3) float
    iterations : int
    nuisance : (n, m, 3) float, optional
        Structured 3D landmark noise (:attr:`RigLandmarks.pose_residuals`), projected by each
        frame's pose and passed to :func:`solve_weights`.
    **solve_options
        Passed to :func:`solve_weights`.

    Returns
    -------
    weights : (f, K) float64
    rotations : (f, 3, 3) float64
        Head rotation (model -> camera) per frame.
    residual : (f,) float64
        RMS 2D residual, in units of ``neutral`` (divided by the scale).
    """
    f = points2d.shape[0]
    w = np.zeros((f, basis.shape[0]))
    for it in range(iterations):
        shapes = neutral[None] + np.einsum("fk,kmi->fmi", w, basis)
        rot, s, t, _ = weak_perspective_fit(shapes, points2d)
        proj = s[:, None, None, None] * np.einsum("fij,kmj->fkmi", rot[:, :2], basis)
        base = s[:, None, None] * np.einsum("fij,mj->fmi", rot[:, :2], neutral) + t[:, None]
        noise = None if nuisance is None else s[:, None, None, None] * np.einsum("fij,nmj->fnmi", rot[:, :2], nuisance)
        w = solve_weights(proj, points2d - base, init=w if it else None, nuisance=noise, **solve_options)
    shapes = neutral[None] + np.einsum("fk,kmi->fmi", w, basis)
    rot, s, t, rms = weak_perspective_fit(shapes, points2d)
    return w, rot, rms / s


def capture_performance(frames_or_tracks, rig, *, rig_lm: RigLandmarks | None = None, yup: bool | None = None,
                        smoothness: float = 0.5, ridge: float = 1e-3, sparsity: float = 0.05, segment: int | None = None,
                        neutral_frames: int = 5, method: str = "aligned", reference: str = "rig", symmetry: float = 2.0,
                        max_residual: float = 4.0, pose_noise: float | None = 1.0, pose_model: str = "wide",
                        pose_kernel: float = 10.0, reweight: bool = True, smooth: bool = True) -> Performance:
    """Capture the performer's expressions frame by frame as weights of the target rig (4.7).

    Parameters
    ----------
    frames_or_tracks : VideoFrames or Tracks
        The performer's video (tracked here) or its landmark tracks.
    rig : Rig or Template
        The target: ``rest`` Mesh, ``names``, ``deltas (K, N, 3)``.
    rig_lm : RigLandmarks, optional
        Precomputed :func:`rig_landmarks` (reuse it for several videos); ``yup``: see there.
    smoothness, ridge, sparsity, symmetry, reweight :
        See :func:`solve_weights` (symmetry on the rig's left/right pairs; reweight for ``"aligned"``).
    segment : int, optional
        Which face segment (one person) to follow; default the longest.
    neutral_frames : int
        The performer's neutral is the robust mean of this many most neutral frames.
    max_residual : float
        Frames whose fit residual exceeds ``max(median + max_residual * 1.4826 MAD, 1.5 median)``
        are dropped (occlusions the detector does not report) and listed in ``lost``.
    reference : {"rig", "performer"}
        Expressions are displacements from the rig's rest landmarks, seen in the performer's space
        (default: works when the performer is never neutral, as in the shared clip, whose "neutral"
        frame already smiles), or from the performer's own neutral (right when the performer starts
        neutral and differs much from the rig). Same result when the rig is the performer's own
        face (synthetic benchmark: MAE 0.041 both ways on a 5-shape rig).
    pose_noise : float or None
        Whiten the displacements by the detector's response to head rotation (:attr:`RigLandmarks.pose_residuals`)
        with this white floor (``nuisance_floor`` of :func:`solve_weights`); ``None``: plain least
        squares (synthetic benchmark, 3 seeds: brow correlations 0.36-0.95 -> >= 0.95).
    pose_model : {"wide", "near"}, pose_kernel : float
        ``"wide"`` (default, ``method="aligned"``): each frame's displacement is corrected by what the
        detector reports for the rig's neutral face at its head pose (:func:`~lifelike.video.posemodel.pose_offsets`),
        whitened against the near-frontal pose residuals plus the spread of the nearest grid residuals
        about it, weighted over ``1.5 pose_kernel`` degrees (:func:`~lifelike.video.posemodel.pose_noise_samples`),
        and solved on the basis at its pose where that was measured (:func:`~lifelike.video.posemodel.posed_basis`,
        ~0.6 MB a frame for 52 shapes). ``"near"``: near-frontal whitening, frontal basis, every frame.
    method : {"projected", "aligned"}
        ``"projected"``: pose and weights fitted to the 2D landmarks (:func:`fit_projected`);
        ``"aligned"``: 3D similarity alignment of the detector's 3D landmarks to the neutral, then
        the weights on the 3D displacement (x, y, z weighted 1, 1, 0.5).
    smooth : bool
        One-euro filter on the weights and head rotations (:mod:`lifelike.video.smoothing`); False: raw.

    Raises
    ------
    VideoError
        No face in any frame.
    """
    if not isinstance(frames_or_tracks, (Tracks, VideoFrames)):
        raise TypeError("capture_performance needs VideoFrames or Tracks")
    tracks = frames_or_tracks if isinstance(frames_or_tracks, Tracks) else track_landmarks(frames_or_tracks)
    if tracks.points.shape[1] != 478:
        raise VideoError("performance capture needs the 478 MediaPipe landmarks per frame")
    lost_all = ~tracks.tracked
    tracks = tracks.restricted(tracks.segment_mask(segment))
    rl = rig_landmarks(rig, yup=yup) if rig_lm is None else rig_lm
    ok, order, neutral = _performer_neutral(tracks, rl.rest, neutral_frames)
    # flowed landmarks are the last detected face moved by a 2D similarity: neither its expression
    # nor its head turn is this frame's, so the frame's weights lean on its neighbours (FLOW_WEIGHT)
    flowed = tracks.source[ok] == FLOW if tracks.source is not None else np.zeros(ok.size, bool)
    solve = _FrameSolve.between(tracks.points[ok], neutral, rl, reference=reference, method=method, flowed=flowed,
                                pose_model=pose_model, pose_kernel=pose_kernel, yup=rig_arrays(rig, yup)[3],
                                pose_noise=pose_noise, neutral_row=int(order[0]), reweight=reweight,
                                options=dict(smoothness=smoothness, ridge=ridge, sparsity=sparsity,
                                             pairs=mirror_pairs(rl.names), symmetry=symmetry))
    rows, (weights, rotations, residual) = _solve_explained(solve, tracks.indices[ok], max_residual)
    logger.info("performance: %d frames solved (%d lost, %d of other faces), neutral = file frame %d, "
                "median residual %.2f%% of the face", rows.size, int(lost_all.sum()),
                int((~tracks.tracked & ~lost_all).sum()), tracks.indices[ok[order[0]]], 100 * float(np.median(residual)))
    used = ok[rows]
    times = tracks.times[used]
    if smooth:
        weights = np.clip(one_euro(weights, times, WEIGHTS_FILTER), 0.0, 1.0)
        rotations = smooth_rotations(rotations, times, POSE_FILTER)
    return Performance(weights=weights, names=rl.names, head_rotations=rotations, times=times,
                       indices=tracks.indices[used], neutral_index=int(tracks.indices[ok[order[0]]]),
                       lost=tracks.indices[np.setdiff1d(np.arange(tracks.n_frames), used)], residual=residual,
                       smoothed=bool(smooth))


def _solve_explained(solve: "_FrameSolve", file_frames: np.ndarray, max_residual: float):
    """``rows`` kept and ``solve(rows)``: every tracked frame, then, when some have a residual no
    blend of the rig explains (a hand over the face: the detector still returns a face), the
    others solved again without them (they are reported like lost frames)."""
    rows = np.arange(file_frames.size)
    solved = solve(rows)
    bad = _unexplained(solved[2], max_residual)
    if bad.any() and (~bad).sum() >= 2:
        logger.warning("performance: %d frame(s) dropped, no expression of the rig explains their landmarks "
                       "(occluded?): file frames %s", int(bad.sum()), ", ".join(map(str, file_frames[bad][:20])))
        rows = rows[~bad]
        solved = solve(rows)
    return rows, solved


def _performer_neutral(tracks: Tracks, rest: np.ndarray, neutral_frames: int):
    """The tracked frames ``ok (n,)``, their order by neutrality ``order`` (the most neutral first,
    at most ``neutral_frames``) and the performer's robust neutral ``(478, 3)``."""
    # Neutral = closest to the rig's rest landmarks (the thesis's S_S(0)); the performer's own
    # median shape would be a mid-expression shape in a lively clip.
    sel = select_neutral(tracks, rest, refine=0)
    ok = np.flatnonzero(tracks.tracked)
    pts = tracks.points[ok]
    order = np.argsort(np.where(sel.neutral[ok], sel.errors[ok], np.inf))[:max(1, neutral_frames)]
    # Robust neutral: the best few neutral frames, aligned to the best one, averaged.
    aligned_best, _ = align_to_neutral(pts[order], pts[order[0]])
    return ok, order, np.median(aligned_best, axis=0)


def _unexplained(residual: np.ndarray, max_residual: float) -> np.ndarray:
    """``(f,) bool`` frames whose residual exceeds ``max(median + max_residual MAD, 1.5 median)``."""
    med = float(np.median(residual))
    mad = 1.4826 * float(np.median(np.abs(residual - med)))
    return residual > max(med + max_residual * mad, 1.5 * med)


@dataclass(frozen=True)
class _FrameSolve:
    """Weights, head rotations and residuals for any subset of the tracked frames: what the
    solve of :func:`capture_performance` shares between its first pass and the one without the
    unexplained frames.

    ``r, s, t`` (each with a leading axis of 1) is the similarity from the performer's neutral to
    the rig's rest landmarks (the chapter-4 landmark alignment); ``neutral`` is the reference the
    displacements are taken from, in the performer's space, and ``model`` the same in the rig's.
    """

    points: np.ndarray
    neutral: np.ndarray
    model: np.ndarray
    r: np.ndarray
    s: np.ndarray
    rl: RigLandmarks
    size: float
    noise: np.ndarray | None
    options: dict
    method: str
    pose_model: str
    pose_kernel: float
    yup: bool
    neutral_row: int
    reweight: bool = False
    flowed: np.ndarray | None = None

    @classmethod
    def between(cls, points, neutral, rl: RigLandmarks, *, reference, pose_noise, options, **settings) -> "_FrameSolve":
        r, s, t = similarity_procrustes(neutral, rl.rest[None])
        if reference == "rig":  # displacements from the rig's own rest, seen in the performer's space
            neutral = (rl.rest - t[0]) @ r[0] / s[0]
        elif reference != "performer":
            raise ValueError(f"unknown reference {reference!r}; use 'performer' or 'rig'")
        model = s[0] * neutral @ r[0].T + t[0]
        size = float(np.linalg.norm(np.ptp(rl.rest, axis=0)))
        noise = rl.pose_residuals if pose_noise else None
        if noise is not None:
            options = {**options, "nuisance_floor": pose_noise}
        return cls(points=points, neutral=neutral, model=model, r=r, s=s, rl=rl, size=size, noise=noise,
                   options=options, **settings)

    def __call__(self, rows: np.ndarray):
        if self.method == "projected":
            w, rot, rms = fit_projected(self.points[rows, :, :2], self.model, self.rl.deltas, nuisance=self.noise,
                                        **self.options)
            return w, rot @ np.transpose(rot[int(np.argmin(np.abs(rows - self.neutral_row)))]), rms / self.size
        if self.method == "aligned":
            return self._aligned(rows)
        raise ValueError(f"unknown method {self.method!r}; use 'projected' or 'aligned'")

    def _aligned(self, rows: np.ndarray):
        r, s, rl = self.r, self.s, self.rl
        aligned, rot = align_to_neutral(self.points[rows], self.neutral)
        d_rig = s[0] * np.einsum("fmj,ij->fmi", aligned - self.neutral, r[0])
        frame_noise, basis = self.noise, rl.deltas
        if self.pose_model == "wide" and rl.wide_rotations is not None and self.noise is not None:
            # the head pose of each frame among the wide calibration renderings (rig -> image)
            turn = rot @ r[0].T
            frontal = np.diag(YUP_FLIP) if self.yup else np.eye(3)
            offsets = pose_offsets(turn, rl, frontal)
            d_rig = d_rig - offsets
            frame_noise = pose_noise_samples(turn, rl, frontal, offsets, 1.5 * self.pose_kernel)
            if rl.posed_deltas is not None:
                basis = posed_basis(turn, rl, frontal)
        elif self.pose_model not in ("wide", "near"):
            raise ValueError(f"unknown pose_model {self.pose_model!r}; use 'wide' or 'near'")
        frames = None if self.flowed is None or not self.flowed[rows].any() else np.where(self.flowed[rows], FLOW_WEIGHT, 1.0)
        w = solve_weights(basis, d_rig, coordinate_weights=np.array([1.0, 1.0, 0.5]), nuisance=frame_noise,
                          reweight=self.reweight, frame_weights=frames, **self.options)
        fit = np.einsum("fk,kmi->fmi", w, basis) if basis.ndim == 3 else np.einsum("fk,fkmi->fmi", w, basis)
        return w, rot, np.sqrt(((fit - d_rig) ** 2).sum(axis=2).mean(axis=1)) / self.size
