"""Performance capture: a performer's video drives a target rig (thesis 4.7, Fig. 4.6).

Per frame, the performer's 478 landmarks (3D, image space) are rigidly aligned to their neutral
frame (similarity Procrustes, Huber-reweighted so the moving mouth and brows do not tilt the head);
what remains is the expression ``d_t = aligned_t - neutral`` (478 x 3). It is carried to the
target rig by the similarity between the performer's neutral landmarks and the same landmarks on
the rig (found by rendering the rig's rest mesh and running the same detector, as the rig stage
does for templates), and solved for the rig's blendshape weights: the rig's own landmark response
per blendshape ``A (478*3 x K)``, by bounded least squares over all frames with a temporal
smoothness term (:func:`~lifelike.video.weights.solve_weights`).

Both the basis and the detector's non-rigid response to head rotation are *measured*: the rig is
rendered at rest, with each blendshape, and at rest under a few head rotations, and the same
detector runs on every rendering (:func:`rig_landmarks`). The last set is the detector's "pose
noise": under 10 degrees of yaw a neutral face's brow landmarks move as much as a brow raise does,
so the solve whitens the displacements by it (a generalised least squares) instead of reading a
head turn as a frown.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.cache import cache_dir, cached_arrays
from lifelike.errors import TemplateError, VideoError
from lifelike.video.neutral import select_neutral
from lifelike.video.procrustes import similarity_procrustes, weak_perspective_fit
from lifelike.video.reader import VideoFrames
from lifelike.video.smoothing import POSE_FILTER, WEIGHTS_FILTER, one_euro, smooth_rotations
from lifelike.video.tracking import Tracks, track_landmarks
from lifelike.video.weights import mirror_pairs, solve_weights

__all__ = ["Performance", "RigLandmarks", "rig_landmarks", "calibration_poses", "capture_performance", "solve_weights",
           "align_to_neutral", "fit_projected", "mirror_pairs"]

logger = logging.getLogger(__name__)

_YUP = np.array([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class RigLandmarks:
    """The performer's landmark model placed on a rig.

    Attributes
    ----------
    rest : (478, 3) float64
        Landmarks on the rig's rest surface, in the rig's space.
    deltas : (K, 478, 3) float64
        How each blendshape moves them.
    names : tuple of str
    pose_residuals : (n, 478, 3) float64, optional
        What the detector reports for the rig's *rest* face under ``n`` head rotations, in the
        rig's space, after the same robust similarity alignment as a performer's frame: zero for
        a detector that rotated rigidly, in fact several pixels at the brows for 10 degrees of
        yaw. :func:`solve_weights` treats them as structured noise (``nuisance``).
    wide_residuals : (n, 478, 3) float64, optional
        The same for the rest face under ``n`` head rotations over the whole range a performer
        turns (+-60 yaw, +-30 pitch, +-8 roll by default), where the detector's non-rigid response
        is larger and depends on the pose.
    wide_rotations : (n, 3, 3) float64, optional
        The head rotation the alignment found in each of those renderings, as the rotation from
        :attr:`rest` (rig space) to the rendering's landmarks: where a performer's frame lies among
        them (:func:`pose_offsets`, :func:`pose_noise_samples`).
    """

    rest: np.ndarray
    deltas: np.ndarray
    names: tuple[str, ...]
    pose_residuals: np.ndarray | None = None
    wide_residuals: np.ndarray | None = None
    wide_rotations: np.ndarray | None = None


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


def _rig_arrays(rig, yup: bool | None):
    rest = getattr(rig, "rest", None)
    names = getattr(rig, "names", None)
    deltas = getattr(rig, "deltas", None)
    if rest is None or names is None or deltas is None:
        raise TemplateError("the rig needs rest (Mesh), names and deltas (K, N, 3)")
    if yup is None:
        yup = type(rig).__name__ == "Template"  # templates are Y up; rigs on photos are image space
    return rest, tuple(names), np.asarray(deltas, np.float64), bool(yup)


def calibration_poses(n: int, extent=(30.0, 15.0, 8.0)) -> np.ndarray:
    """``(n, 3)`` head rotations (yaw, pitch, roll in degrees, Y-up ``"yxz"`` Euler angles) spread
    evenly over ``+-extent`` (a Halton sequence, unscrambled: the same poses on every run)."""
    from scipy.stats import qmc  # noqa: PLC0415

    if n <= 0:
        return np.zeros((0, 3))
    return (qmc.Halton(3, scramble=False).random(n + 1)[1:] * 2.0 - 1.0) * np.asarray(extent, np.float64)


def rig_landmarks(rig, *, yup: bool | None = None, amount=(0.5, 1.0), width: int = 640, height: int = 480,
                  pose_samples: int = 48, pose_extent=(30.0, 15.0, 8.0), wide_samples: int = 96,
                  wide_extent=(60.0, 30.0, 8.0), cache: bool | str | os.PathLike = True) -> RigLandmarks:
    """How the landmark detector sees a rig: its rest landmarks and each blendshape's effect.

    The rig's rest mesh and each blendshape at the weights ``amount`` are rendered frontally (fixed
    framing), the same detector that tracks the performer (:func:`track_landmarks`, one kept
    graph: ~10 ms a rendering, not the 0.46 s of the photo detector) finds the 478 landmarks, and
    the displacement after a robust similarity alignment to the rest, as a least-squares slope
    over the amounts, is the blendshape's landmark basis. Measured, this *detector-space* basis is
    what makes the solve work: lifting the rest landmarks onto the surface and moving them with the
    blendshape geometry predicts what the detector reports badly (cosine 0.2 for a brow, -0.1 for a
    blink, 0.6 and half the amplitude for jawOpen on the default head), because the detector
    under-reacts to eyelids, brows and lips in a consistent way on the performer and on the rig.

    Parameters
    ----------
    rig : Rig or Template (anything with ``rest``, ``names``, ``deltas``)
    yup : bool, optional
        Whether the rig is Y up / facing +Z (default: True for a ``Template``, else image space).
    amount : float or sequence of float
        Blendshape weights rendered for each basis vector; the basis is the slope through 0 of the
        detector's response (it is not linear: on the 52-shape default head, 0.5 and 1.0 beat 1.0
        alone, e.g. smile correlation 0.83 -> 0.90 on the hardest benchmark seed).
    pose_samples : int
        The rest face is also rendered under this many head rotations
        (:func:`calibration_poses` over ``pose_extent`` degrees of yaw, pitch, roll): what the
        detector then reports beyond a rigid motion is :attr:`RigLandmarks.pose_residuals`
        (0: none; the brow channels then follow head turns instead of the brows). 48 over
        +-30/15/8 degrees beat 24 over +-20/12/6 and every other set measured (DESIGN, Video).
    wide_samples, wide_extent :
        More rest renderings over the whole range of head turns (default 96 over +-60 yaw, +-30
        pitch, +-8 roll): :attr:`RigLandmarks.wide_residuals` and ``wide_rotations``, used per
        frame at that frame's pose (:func:`capture_performance` ``pose_model="wide"``).
    cache : bool or path
        Keep the result in ``$XDG_CACHE_HOME/lifelike/rig-landmarks`` (or this folder), keyed by a
        hash of the rig's arrays, these parameters and the detector's version: the ~150 renderings
        take most of a minute, and a rig is usually driven by many videos. ``False``: always build.

    Raises
    ------
    TemplateError
        No face is found on the rig's frontal rendering.
    """
    rest, names, deltas, yup = _rig_arrays(rig, yup)
    amounts = np.atleast_1d(np.asarray(amount, np.float64))
    if amounts.size == 0 or np.any(amounts == 0):
        raise ValueError("amount must hold non-zero blendshape weights")
    lm_box = getattr(rig, "landmarks", None)
    settings = (amounts, width, height, pose_samples, np.asarray(pose_extent, np.float64), wide_samples,
                np.asarray(wide_extent, np.float64))

    def build() -> dict[str, np.ndarray]:
        found = _measure_rig_landmarks(rest, names, deltas, yup, lm_box, *settings)
        arrays = dict(rest=found.rest, deltas=found.deltas, names=np.array(names, dtype=str))
        for key in ("pose_residuals", "wide_residuals", "wide_rotations"):
            if getattr(found, key) is not None:
                arrays[key] = getattr(found, key)
        return arrays

    if cache is False:
        arrays = build()
    else:
        folder = Path(cache) if cache is not True else cache_dir() / "rig-landmarks"
        key = _rig_key(rest, names, deltas, yup, lm_box, settings)
        arrays = cached_arrays(folder / f"{key}.npz", build, "the rig's landmark basis")
    return RigLandmarks(rest=arrays["rest"], deltas=arrays["deltas"], names=names,
                        pose_residuals=arrays.get("pose_residuals"), wide_residuals=arrays.get("wide_residuals"),
                        wide_rotations=arrays.get("wide_rotations"))


# bump when the measurement below changes what it returns for the same rig
_RIG_LANDMARKS_VERSION = "rig-landmarks-3"


def _rig_key(rest, names, deltas, yup, lm_box, settings) -> str:
    """A hash of everything :func:`_measure_rig_landmarks` reads, and of the detector's version."""
    from importlib import metadata  # noqa: PLC0415

    digest = hashlib.sha256(f"{_RIG_LANDMARKS_VERSION}|{metadata.version('mediapipe')}|{yup}|{names}".encode())
    for array in (rest.vertices, rest.triangles, deltas, lm_box, *settings):
        if array is not None:
            a = np.ascontiguousarray(array)
            digest.update(f"{a.dtype}{a.shape}".encode())
            digest.update(a.tobytes())
    return digest.hexdigest()[:24]


def _measure_rig_landmarks(rest, names, deltas, yup, lm_box, amounts, width, height, pose_samples,
                           pose_extent, wide_samples=0, wide_extent=(60.0, 30.0, 8.0)) -> RigLandmarks:
    """:func:`rig_landmarks` without its cache: render, detect, fit the slopes."""
    from lifelike.video.render import face_colours, framing  # noqa: PLC0415

    flip = np.ones(3) if yup else _YUP
    v0 = rest.vertices * flip
    # A rig on a photo (image space) has only the face: frame the whole mesh then.
    box = v0 if lm_box is None else np.asarray(lm_box) * flip
    frame = framing(box, width, height, fill=0.9 if lm_box is None else 0.8)
    colours = face_colours(v0, np.asarray(lm_box) * flip) if lm_box is not None else None
    centre = v0.mean(axis=0)  # head rotations about the centroid
    poses = np.concatenate([calibration_poses(pose_samples, pose_extent), calibration_poses(wide_samples, wide_extent)])
    rotations = Rotation.from_euler("yxz", poses, degrees=True).as_matrix()
    shapes = [v0] + [v0 + a * d * flip for d in deltas for a in amounts]
    shapes += [(v0 - centre) @ r.T + centre for r in rotations]
    points = _detect_renderings(shapes, rest.triangles, frame, colours)
    if not np.isfinite(points[0]).all():
        raise TemplateError("no face found on a frontal rendering of the rig; it cannot be driven")
    n = len(shapes)
    p0 = points[0]
    seen = np.isfinite(points[1:]).all(axis=(1, 2))
    to_rig = frame.to_model if yup else (lambda d: frame.to_model(d) * _YUP)
    response = np.zeros((n - 1,) + p0.shape)
    if seen.any():
        aligned, _ = align_to_neutral(points[1:][seen], p0)
        response[seen] = to_rig(aligned - p0)
    k, na = len(names), amounts.size
    resp = response[: k * na].reshape((k, na) + p0.shape)
    ok = seen[: k * na].reshape(k, na)
    a = amounts[None, :] * ok
    basis = np.einsum("ka,kami->kmi", a, resp) / np.maximum((a * a).sum(axis=1), 1e-12)[:, None, None]
    if not ok.all():
        logger.warning("rig landmarks: no face on %d blendshape rendering(s) (%s); fitted from the others",
                       int((~ok).sum()), ", ".join(sorted({names[i] for i in np.flatnonzero(~ok.all(axis=1))})))
    rest_rig = to_rig(p0 - frame.offset)
    sets = []
    for first, count in ((k * na, pose_samples), (k * na + pose_samples, wide_samples)):
        turned = seen[first : first + count]
        if turned.size and not turned.all():
            logger.info("rig landmarks: no face on %d of %d turned renderings; left out", int((~turned).sum()), turned.size)
        picked = np.flatnonzero(turned) + first
        rotations = align_to_neutral(points[1:][picked], rest_rig)[1] if picked.size else None
        sets.append((response[picked] if picked.size else None, rotations))
    return RigLandmarks(rest=rest_rig, deltas=basis, names=names, pose_residuals=sets[0][0],
                        wide_residuals=sets[1][0], wide_rotations=sets[1][1])


def _detect_renderings(shapes, triangles, frame, colours, chunk: int = 32) -> np.ndarray:
    """``(len(shapes), 478, 3)`` landmarks of each shape's frontal rendering (NaN: no face), through
    one kept tracker graph per chunk of renderings (bounded memory: 32 frames are 28 MB)."""
    from lifelike.video.render import render_frontal  # noqa: PLC0415

    out = np.full((len(shapes), 478, 3), np.nan)
    for a in range(0, len(shapes), chunk):
        pixels = np.stack([render_frontal(v, triangles, frame, colours) for v in shapes[a : a + chunk]])
        n = pixels.shape[0]
        try:
            tracks = track_landmarks(VideoFrames(pixels=pixels, times=np.arange(n, dtype=np.float64),
                                                 indices=np.arange(n, dtype=np.int64), fps=1.0, path="rig renderings"),
                                     follow=False)
        except VideoError:
            continue  # no face on any of them
        out[a : a + n] = tracks.points
    return out


def align_to_neutral(points: np.ndarray, neutral: np.ndarray, *, iterations: int = 3, huber: float = 2.0):
    """Similarity-align each frame's landmarks to the neutral ones, robustly.

    Parameters
    ----------
    points : (f, m, 3) float
    neutral : (m, 3) float

    Returns
    -------
    aligned : (f, m, 3) float64
        ``s R^T (p - t)``-style: each frame in the neutral frame's pose and scale.
    rotations : (f, 3, 3) float64
        ``R`` with ``p ~ s neutral R^T + t``.
    """
    f, m = points.shape[:2]
    w = np.ones((f, m))
    for _ in range(iterations + 1):
        rot, s, t = similarity_procrustes(neutral, points, w)
        pred = s[:, None, None] * np.einsum("fij,mj->fmi", rot, neutral) + t[:, None]
        r = np.linalg.norm(points - pred, axis=2)
        sigma = 1.4826 * np.median(r, axis=1, keepdims=True) + 1e-12
        w = np.minimum(1.0, huber * sigma / np.maximum(r, 1e-300))
    aligned = np.einsum("fmj,fji->fmi", points - t[:, None], rot) / s[:, None, None]
    return aligned, rot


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


def _angles(rotations: np.ndarray, calib: np.ndarray) -> np.ndarray:
    """``(f, n)`` geodesic angle in degrees between each frame's rotation and each calibration one."""
    cos = (np.einsum("fij,nij->fn", rotations, calib) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose_offsets(rotations: np.ndarray, rig_lm: RigLandmarks, frontal: np.ndarray, sigma: float = 10.0) -> np.ndarray:
    """``(f, 478, 3)`` what the detector reports, beyond a rigid motion, for the rig's *neutral*
    face at each frame's head rotation: a Gaussian-kernel (Nadaraya-Watson) average of
    :attr:`RigLandmarks.wide_residuals` over the geodesic angle between the frame's rotation and
    theirs (``sigma`` degrees), the frontal rendering (rotation ``frontal``, residual 0 by
    definition) included.

    Parameters
    ----------
    rotations : (f, 3, 3) float
        Rotation from the rig's rest landmarks (rig space) to each frame's landmarks.
    rig_lm : RigLandmarks
        With ``wide_residuals`` and ``wide_rotations``.
    frontal : (3, 3) float
        The same rotation for the frontal rendering (rig space -> screen).
    """
    calib = np.concatenate([np.asarray(frontal, np.float64)[None], rig_lm.wide_rotations])
    residuals = np.concatenate([np.zeros((1,) + rig_lm.wide_residuals.shape[1:]), rig_lm.wide_residuals])
    kernel = np.exp(-0.5 * (_angles(rotations, calib) / sigma) ** 2) + 1e-300
    kernel /= kernel.sum(axis=1, keepdims=True)
    return np.einsum("fn,nmi->fmi", kernel, residuals)


def pose_noise_samples(rotations: np.ndarray, rig_lm: RigLandmarks, sigma: float = 15.0, count: int = 16) -> np.ndarray:
    """``(f, n + count, 478, 3)`` per-frame samples of the detector's pose noise for the whitening:
    the near-frontal :attr:`RigLandmarks.pose_residuals` for every frame, plus the ``count``
    :attr:`RigLandmarks.wide_residuals` nearest the frame's rotation, scaled by
    ``exp(-(angle / sigma)^2 / 4)`` (the square root of a Gaussian weight): a frame near the
    front is whitened as before, a turned one also against what the detector does at its pose."""
    angle = _angles(rotations, rig_lm.wide_rotations)
    near = np.argsort(angle, axis=1)[:, :count]
    weight = np.exp(-0.25 * (np.take_along_axis(angle, near, axis=1) / sigma) ** 2)
    base = np.broadcast_to(rig_lm.pose_residuals, (rotations.shape[0],) + rig_lm.pose_residuals.shape)
    return np.concatenate([base, weight[:, :, None, None] * rig_lm.wide_residuals[near]], axis=1)


def capture_performance(frames_or_tracks, rig, *, rig_lm: RigLandmarks | None = None, yup: bool | None = None,
                        smoothness: float = 0.5, ridge: float = 1e-3, sparsity: float = 0.05,
                        segment: int | None = None,
                        neutral_frames: int = 5, method: str = "aligned",
                        reference: str = "rig", symmetry: float = 2.0, max_residual: float = 4.0,
                        pose_noise: float | None = 1.0, pose_model: str = "wide", pose_kernel: float = 10.0,
                        smooth: bool = True) -> Performance:
    """Capture the performer's expressions frame by frame as weights of the target rig (4.7).

    Parameters
    ----------
    frames_or_tracks : VideoFrames or Tracks
        The performer's video (tracked here) or its landmark tracks.
    rig : Rig or Template
        The target: ``rest`` Mesh, ``names``, ``deltas (K, N, 3)``.
    rig_lm : RigLandmarks, optional
        Precomputed :func:`rig_landmarks` (reuse it for several videos).
    yup : bool, optional
        See :func:`rig_landmarks`.
    smoothness, ridge, sparsity, symmetry : float
        See :func:`solve_weights` (symmetry acts on the rig's left/right pairs).
    segment : int, optional
        Which face segment (one person) to follow; default the longest.
    neutral_frames : int
        The performer's neutral is the robust mean of this many most neutral frames.
    max_residual : float
        Frames whose fit residual exceeds ``max(median + max_residual * 1.4826 MAD, 1.5 median)``
        are dropped (occlusions the detector does not report) and listed in ``lost``.
    reference : {"rig", "performer"}
        Expressions are displacements from the rig's rest landmarks, seen in the performer's space
        (default: works when the performer is never neutral, as in the shared clip, where the
        performer's own "neutral" frame already smiles and a bigger smile barely registered; the
        identity difference between performer and rig then shows as a constant offset), or from
        the performer's own neutral (robust mean of the most neutral frames; right when the
        performer starts neutral and differs much from the rig). Same result when the rig is the
        performer's own face (synthetic benchmark: MAE 0.041 both ways on a 5-shape rig).
    pose_noise : float or None
        Whiten the landmark displacements by the detector's response to head rotation
        (:attr:`RigLandmarks.pose_residuals`) with this white floor (``nuisance_floor`` of
        :func:`solve_weights`); ``None``: plain least squares. On the synthetic benchmark (3 seeds)
        brow correlations rose from 0.36-0.95 to >= 0.95.
    pose_model : {"wide", "near"}
        ``"wide"`` (default, ``method="aligned"``): each frame's displacement is first corrected by
        what the detector reports for the rig's neutral face at that frame's head rotation
        (:func:`pose_offsets`, kernel ``pose_kernel`` degrees over the wide calibration), and
        whitened against the near-frontal pose residuals plus the wide ones nearest its pose
        (:func:`pose_noise_samples`): head turns up to +-60 degrees. ``"near"``: the near-frontal
        whitening only, the same for every frame (the previous model).
    pose_kernel : float
        Width in degrees of that kernel.
    method : {"projected", "aligned"}
        ``"projected"``: pose and weights fitted to the 2D landmarks (:func:`fit_projected`);
        ``"aligned"``: 3D similarity alignment of the detector's 3D landmarks to the neutral, then
        the weights on the 3D displacement (x, y, z weighted 1, 1, 0.5).
    smooth : bool
        One-euro filter on the weights and head rotations (:data:`~lifelike.video.smoothing.WEIGHTS_FILTER`,
        :data:`~lifelike.video.smoothing.POSE_FILTER`); False: the solve's raw values.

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
    yup_rig = _rig_arrays(rig, yup)[3]
    # Neutral = closest to the rig's rest landmarks (the thesis's S_S(0)); the performer's own
    # median shape would be a mid-expression shape in a lively clip.
    sel = select_neutral(tracks, rl.rest, refine=0)
    ok = np.flatnonzero(tracks.tracked)
    pts = tracks.points[ok]
    order = np.argsort(np.where(sel.neutral[ok], sel.errors[ok], np.inf))[:max(1, neutral_frames)]
    ref = pts[order[0]]
    # Robust neutral: the best few neutral frames, aligned to the best one, averaged.
    aligned_best, _ = align_to_neutral(pts[order], ref)
    neutral = np.median(aligned_best, axis=0)
    # The performer's neutral in the rig's space (one similarity: the chapter-4 landmark alignment),
    # then pose + weights from the 2D landmarks of every frame.
    r, s, t = similarity_procrustes(neutral, rl.rest[None])
    if reference == "rig":  # displacements from the rig's own rest, seen in the performer's space
        neutral = (rl.rest - t[0]) @ r[0] / s[0]
    elif reference != "performer":
        raise ValueError(f"unknown reference {reference!r}; use 'performer' or 'rig'")
    model = s[0] * neutral @ r[0].T + t[0]
    size = float(np.linalg.norm(np.ptp(rl.rest, axis=0)))
    options = dict(smoothness=smoothness, ridge=ridge, sparsity=sparsity, pairs=mirror_pairs(rl.names),
                   symmetry=symmetry)
    noise = rl.pose_residuals if pose_noise else None
    if noise is not None:
        options["nuisance_floor"] = pose_noise

    def solve(rows):
        if method == "projected":
            w, rot, rms = fit_projected(pts[rows, :, :2], model, rl.deltas, nuisance=noise, **options)
            return w, rot @ np.transpose(rot[int(np.argmin(np.abs(rows - order[0])))]), rms / size
        if method == "aligned":
            aligned, rot = align_to_neutral(pts[rows], neutral)
            d_rig = s[0] * np.einsum("fmj,ij->fmi", aligned - neutral, r[0])
            frame_noise = noise
            if pose_model == "wide" and rl.wide_rotations is not None and noise is not None:
                # the head pose of each frame among the wide calibration renderings (rig -> image)
                turn = rot @ r[0].T
                d_rig = d_rig - pose_offsets(turn, rl, np.diag(_YUP) if yup_rig else np.eye(3), pose_kernel)
                frame_noise = pose_noise_samples(turn, rl, 1.5 * pose_kernel)
            elif pose_model not in ("wide", "near"):
                raise ValueError(f"unknown pose_model {pose_model!r}; use 'wide' or 'near'")
            basis = rl.deltas
            w = solve_weights(basis, d_rig, coordinate_weights=np.array([1.0, 1.0, 0.5]), nuisance=frame_noise,
                              **options)
            fit = np.einsum("fk,kmi->fmi", w, basis)
            return w, rot, np.sqrt(((fit - d_rig) ** 2).sum(axis=2).mean(axis=1)) / size
        raise ValueError(f"unknown method {method!r}; use 'projected' or 'aligned'")

    rows = np.arange(ok.size)
    weights, rotations, residual = solve(rows)
    # Frames no blend of the rig explains (a hand over the face: the detector still returns a face)
    # are dropped and reported like lost frames, and the rest solved again without them.
    med = float(np.median(residual))
    mad = 1.4826 * float(np.median(np.abs(residual - med)))
    bad = residual > max(med + max_residual * mad, 1.5 * med)
    if bad.any() and (~bad).sum() >= 2:
        logger.warning("performance: %d frame(s) dropped, no expression of the rig explains their landmarks "
                       "(occluded?): file frames %s", int(bad.sum()),
                       ", ".join(map(str, tracks.indices[ok[bad]][:20])))
        rows = rows[~bad]
        weights, rotations, residual = solve(rows)
    segment_lost = ~tracks.tracked & ~lost_all
    logger.info("performance: %d frames solved (%d lost, %d of other faces), neutral = file frame %d, "
                "median residual %.2f%% of the face", rows.size, int(lost_all.sum()), int(segment_lost.sum()),
                tracks.indices[ok[order[0]]], 100 * float(np.median(residual)))
    used = ok[rows]
    dropped = np.setdiff1d(np.arange(tracks.n_frames), used)
    times = tracks.times[used]
    if smooth:
        weights = np.clip(one_euro(weights, times, WEIGHTS_FILTER), 0.0, 1.0)
        rotations = smooth_rotations(rotations, times, POSE_FILTER)
    return Performance(weights=weights, names=rl.names, head_rotations=rotations, times=times,
                       indices=tracks.indices[used], neutral_index=int(tracks.indices[ok[order[0]]]),
                       lost=tracks.indices[dropped], residual=residual, smoothed=bool(smooth))
