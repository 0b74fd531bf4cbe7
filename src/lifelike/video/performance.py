"""Performance capture: a performer's video drives a target rig (thesis 4.7, Fig. 4.6).

Per frame, the performer's 478 landmarks (3D, image space) are rigidly aligned to their neutral
frame (similarity Procrustes, Huber-reweighted so the moving mouth and brows do not tilt the head);
what remains is the expression ``d_t = aligned_t - neutral`` (478 x 3). It is carried to the
target rig by the similarity between the performer's neutral landmarks and the same landmarks on
the rig (found by rendering the rig's rest mesh and running the same detector, as the rig stage
does for templates), and solved for the rig's blendshape weights: the rig's own landmark response
per blendshape ``A (478*3 x K)``, and for all frames at once

    min_w  sum_t |A w_t - d_t|^2 + lambda sum_t |w_t - w_{t-1}|^2 + mu |w|^2,   0 <= w <= 1,

by block Gauss-Seidel over the frames, each a small bounded least-squares problem solved exactly
by :func:`scipy.optimize.lsq_linear` (BVLS), with the data term reduced through the Cholesky factor
of ``A^T A`` (K x K, so its size does not grow with the 1434 landmark coordinates). The joint
sparse problem through ``lsq_linear``'s trust-region solver took 74 s for 90 frames; the sweeps
take well under a second.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from lifelike.errors import TemplateError, VideoError
from lifelike.video.neutral import select_neutral
from lifelike.video.procrustes import similarity_procrustes, weak_perspective_fit
from lifelike.video.reader import VideoFrames
from lifelike.video.tracking import Tracks, track_landmarks

__all__ = ["Performance", "RigLandmarks", "rig_landmarks", "capture_performance", "solve_weights",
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
    """

    rest: np.ndarray
    deltas: np.ndarray
    names: tuple[str, ...]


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
    """

    weights: np.ndarray
    names: tuple[str, ...]
    head_rotations: np.ndarray
    times: np.ndarray
    indices: np.ndarray
    neutral_index: int
    lost: np.ndarray
    residual: np.ndarray


def _rig_arrays(rig, yup: bool | None):
    rest = getattr(rig, "rest", None)
    names = getattr(rig, "names", None)
    deltas = getattr(rig, "deltas", None)
    if rest is None or names is None or deltas is None:
        raise TemplateError("the rig needs rest (Mesh), names and deltas (K, N, 3)")
    if yup is None:
        yup = type(rig).__name__ == "Template"  # templates are Y up; rigs on photos are image space
    return rest, tuple(names), np.asarray(deltas, np.float64), bool(yup)


def rig_landmarks(rig, *, yup: bool | None = None, amount: float = 1.0, width: int = 640,
                  height: int = 480) -> RigLandmarks:
    """How the landmark detector sees a rig: its rest landmarks and each blendshape's effect.

    The rig's rest mesh and each blendshape at weight ``amount`` are rendered frontally (fixed
    framing), the same detector that tracks the performer finds the 478 landmarks, and the
    displacement (after a robust similarity alignment to the rest) divided by ``amount`` is the
    blendshape's landmark basis. Measured, this *detector-space* basis is what makes the solve work:
    lifting the rest landmarks onto the surface and moving them with the blendshape geometry
    predicts what the detector reports badly (cosine 0.2 for a brow, -0.1 for a blink, 0.6 and half
    the amplitude for jawOpen on the default head), because the detector under-reacts to eyelids,
    brows and lips in a consistent way on the performer and on the rig alike.

    Parameters
    ----------
    rig : Rig or Template (anything with ``rest``, ``names``, ``deltas``)
    yup : bool, optional
        Whether the rig is Y up / facing +Z (default: True for a ``Template``, else image space).
    amount : float
        Blendshape weight rendered for each basis vector (the detector is not linear in it: on a
        9-shape rig, 1.0 beat 0.7 and a 0.4 + 1.0 slope fit, e.g. pucker correlation 0.49 -> 0.95).

    Raises
    ------
    TemplateError
        No face is found on the rig's frontal rendering.
    """
    from lifelike.errors import NoFaceError  # noqa: PLC0415
    from lifelike.face.landmarks import detect_landmarks  # noqa: PLC0415
    from lifelike.types import Photo  # noqa: PLC0415
    from lifelike.video.render import face_colours, framing, render_frontal  # noqa: PLC0415

    rest, names, deltas, yup = _rig_arrays(rig, yup)
    flip = np.ones(3) if yup else _YUP
    v0 = rest.vertices * flip
    lm_box = getattr(rig, "landmarks", None)
    frame = framing(v0 if lm_box is None else np.asarray(lm_box) * flip, width, height, fill=0.8)
    # A rig on a photo (image space) has only the face: frame the whole mesh then.
    frame = frame if lm_box is not None else framing(v0, width, height, fill=0.9)

    colours = face_colours(v0, np.asarray(lm_box) * flip) if lm_box is not None else None

    def detect(vertices):
        image = render_frontal(vertices, rest.triangles, frame, colours).astype(np.float32) / 255.0
        return detect_landmarks(Photo(pixels=image, path="rig rendering")).points

    try:
        p0 = detect(v0)
        moved = np.stack([detect(v0 + amount * d * flip) for d in deltas]) if len(names) else np.zeros((0, 478, 3))
    except NoFaceError as exc:
        raise TemplateError("no face found on a frontal rendering of the rig; it cannot be driven") from exc
    aligned, _ = align_to_neutral(moved, p0) if len(names) else (moved, None)
    to_rig = frame.to_model if yup else (lambda d: frame.to_model(d) * _YUP)
    at_rest = to_rig(p0 - frame.offset)
    basis = np.stack([to_rig(a - p0) / amount for a in aligned]) if len(names) else moved
    return RigLandmarks(rest=at_rest, deltas=basis, names=names)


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


def solve_weights(basis: np.ndarray, targets: np.ndarray, *, smoothness: float = 0.02, ridge: float = 1e-3,
                  coordinate_weights: np.ndarray | None = None, sweeps: int = 4,
                  sparsity: float = 0.0, init: np.ndarray | None = None, solver: str = "fista",
                  iterations: int = 3000, pairs=(), symmetry: float = 0.0) -> np.ndarray:
    """Bounded least squares for blendshape weights of all frames with a temporal smoothness term.

    Parameters
    ----------
    basis : (K, m, c) or (f, K, m, c) float
        Landmark displacement of each blendshape at weight 1 (the same for every frame, or one per
        frame, e.g. projected by that frame's head pose).
    targets : (f, m, c) float
        Observed displacement per frame.
    smoothness, ridge : float
        ``lambda`` relative to the mean ``trace(A^T A) / K``; ``mu`` per channel relative to that
        channel's ``(A^T A)_kk``.
    sparsity : float
        ``beta`` of an extra ``sum_k beta (A^T A)_kk w_k`` term: few channels explain a frame, and
        each is shrunk by about ``beta / 2`` in weight.
    coordinate_weights : (c,) float, optional
        Weight of each coordinate's residual (MediaPipe's z is the least reliable).
    sweeps : int
        Block Gauss-Seidel sweeps over the frames (alternately forward and backward): each frame's
        bounded least squares (:func:`scipy.optimize.lsq_linear`, BVLS) with its neighbours fixed.
    init : (f, K) float, optional
        Starting weights (default: each frame solved alone).
    solver : {"fista", "bvls"}
        ``"fista"``: accelerated projected gradient on all frames at once (vectorised);
        ``"bvls"``: block Gauss-Seidel of exact per-frame BVLS solves (slow, the reference).
    iterations : int
        FISTA iterations at most.
    pairs : sequence of (int, int)
        Left/right channel pairs (:func:`mirror_pairs`).
    symmetry : float
        ``gamma`` of ``gamma (A^T A)_kk (w_left - w_right)^2`` per pair.

    Returns
    -------
    (f, K) float64 in [0, 1]
    """
    f, m, dim = targets.shape
    per_frame = basis.ndim == 4
    b = basis if per_frame else basis[None]
    k = b.shape[1]
    cw = np.ones(dim) if coordinate_weights is None else np.sqrt(np.asarray(coordinate_weights, np.float64))
    a = np.transpose((b * cw).reshape(b.shape[0], k, -1), (0, 2, 1))  # (f or 1, c m, K)
    d = (targets * cw).reshape(f, -1)
    g = np.einsum("fik,fil->fkl", a, a)
    scale = max(float(np.mean(np.trace(g, axis1=1, axis2=2))) / max(k, 1), 1e-300)
    # Ridge and L1 per channel in proportion to the channel's own strength diag(G): a weak shape
    # (a blink moves a few landmarks by a few mm) is shrunk by the same *weight* as a strong one.
    diag = np.einsum("fkk->fk", g) + 1e-12 * scale
    h = g + ridge * diag[:, :, None] * np.eye(k)  # G + mu = L L^T
    for left, right in (pairs if symmetry > 0 else ()):
        # + gamma (w_L - w_R)^2: the detector moves both eyes (brows) together, so a lone left or
        # right basis vector cannot tell a blink from a wink; a mild symmetry prior splits it.
        gam = symmetry * 0.5 * (diag[:, left] + diag[:, right])
        h[:, left, left] += gam
        h[:, right, right] += gam
        h[:, left, right] -= gam
        h[:, right, left] -= gam
    chol = np.linalg.cholesky(h)
    atd = np.einsum("fik,fi->fk", a, d) if per_frame else d @ a[0]
    rhs = atd - 0.5 * sparsity * diag  # + beta sum(w): an L1 prior, linear since w >= 0
    lam = smoothness * scale if f > 1 else 0.0
    if solver == "bvls":
        w = _block_gauss_seidel(chol, rhs, lam, sweeps, init)
    elif solver == "fista":
        w = _fista(h, rhs, lam, init, iterations)
    else:
        raise ValueError(f"unknown solver {solver!r}; use 'fista' or 'bvls'")
    return np.clip(w, 0.0, 1.0)


def _block_gauss_seidel(chol, rhs, lam, sweeps, init):
    """Exact per-frame BVLS (:func:`scipy.optimize.lsq_linear`) with the neighbours fixed, swept."""
    f, k = rhs.shape
    per_frame = chol.shape[0] > 1
    c = np.stack([np.linalg.solve(chol[t if per_frame else 0], rhs[t]) for t in range(f)])
    lts = np.transpose(chol, (0, 2, 1))  # |A w - d|^2 + mu|w|^2 + beta sum w = |L^T w - c|^2 + const
    root, eye = np.sqrt(lam), np.eye(k)
    w = np.zeros((f, k)) if init is None else np.clip(np.asarray(init, np.float64), 0, 1).copy()
    if init is None:
        for t in range(f):
            w[t] = lsq_linear(lts[t if per_frame else 0], c[t], bounds=(0.0, 1.0), method="bvls").x
    for sweep in range(sweeps if lam > 0 else 0):
        order = range(f) if sweep % 2 == 0 else range(f - 1, -1, -1)
        change = 0.0
        for t in order:
            nb = [w[u] for u in (t - 1, t + 1) if 0 <= u < f]
            a_t = np.concatenate([lts[t if per_frame else 0]] + [root * eye] * len(nb))
            b_t = np.concatenate([c[t]] + [root * v for v in nb])
            new = lsq_linear(a_t, b_t, bounds=(0.0, 1.0), method="bvls").x
            change = max(change, float(np.abs(new - w[t]).max()))
            w[t] = new
        if change < 1e-4:
            break
    return w


def _fista(h, rhs, lam, init, iterations):
    """Accelerated projected gradient on all frames at once (vectorised; monotone restarts).

    Minimises ``sum_t 1/2 w_t^T H_t w_t - rhs_t . w_t + lam/2 sum_t |w_t - w_{t-1}|^2`` over
    ``[0, 1]``; ``h`` is ``(1 or f, K, K)``.
    """
    f, k = rhs.shape
    step = 1.0 / (float(np.linalg.eigvalsh(h).max()) + 4.0 * lam)

    def grad(w):
        g = np.einsum("fkl,fl->fk", np.broadcast_to(h, (f, k, k)), w) - rhs
        if lam > 0 and f > 1:
            lap = 2 * w
            lap[0] -= w[0]
            lap[-1] -= w[-1]
            lap[1:] -= w[:-1]
            lap[:-1] -= w[1:]
            g = g + lam * lap
        return g

    def energy(w):
        e = 0.5 * np.einsum("fk,fkl,fl->", w, np.broadcast_to(h, (f, k, k)), w) - (rhs * w).sum()
        return e + 0.5 * lam * float((np.diff(w, axis=0) ** 2).sum())

    w = np.zeros((f, k)) if init is None else np.clip(np.asarray(init, np.float64), 0, 1)
    y, t, e_prev = w.copy(), 1.0, energy(w)
    for _ in range(iterations):
        w_new = np.clip(y - step * grad(y), 0.0, 1.0)
        e_new = energy(w_new)
        if e_new > e_prev:  # restart the momentum (keeps the descent monotone)
            y, t = w.copy(), 1.0
            continue
        t_new = 0.5 * (1 + np.sqrt(1 + 4 * t * t))
        y = w_new + ((t - 1) / t_new) * (w_new - w)
        if np.abs(w_new - w).max() < 1e-6:
            w = w_new
            break
        w, t, e_prev = w_new, t_new, e_new
    return w


def mirror_pairs(names) -> list[tuple[int, int]]:
    """Index pairs of left/right channels: ``...Left``/``...Right`` (ARKit) or ``..._L``/``..._R``."""
    index = {n: i for i, n in enumerate(names)}
    out = []
    for n, i in index.items():
        for a, b in (("Left", "Right"), ("_L", "_R")):
            if n.endswith(a) and n[: -len(a)] + b in index:
                out.append((i, index[n[: -len(a)] + b]))
    return out


def fit_projected(points2d: np.ndarray, neutral: np.ndarray, basis: np.ndarray, *, iterations: int = 4,
                  **solve_options):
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
        w = solve_weights(proj, points2d - base, init=w if it else None, **solve_options)
    shapes = neutral[None] + np.einsum("fk,kmi->fmi", w, basis)
    rot, s, t, rms = weak_perspective_fit(shapes, points2d)
    return w, rot, rms / s


def capture_performance(frames_or_tracks, rig, *, rig_lm: RigLandmarks | None = None, yup: bool | None = None,
                        smoothness: float = 0.2, ridge: float = 1e-3, sparsity: float = 0.05,
                        segment: int | None = None,
                        neutral_frames: int = 5, method: str = "aligned",
                        reference: str = "rig", symmetry: float = 2.0, max_residual: float = 4.0) -> Performance:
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
    method : {"projected", "aligned"}
        ``"projected"``: pose and weights fitted to the 2D landmarks (:func:`fit_projected`);
        ``"aligned"``: 3D similarity alignment of the detector's 3D landmarks to the neutral, then
        the weights on the 3D displacement (x, y, z weighted 1, 1, 0.5).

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

    def solve(rows):
        if method == "projected":
            w, rot, rms = fit_projected(pts[rows, :, :2], model, rl.deltas, **options)
            return w, rot @ np.transpose(rot[int(np.argmin(np.abs(rows - order[0])))]), rms / size
        if method == "aligned":
            aligned, rot = align_to_neutral(pts[rows], neutral)
            d_rig = s[0] * np.einsum("fmj,ij->fmi", aligned - neutral, r[0])
            w = solve_weights(rl.deltas, d_rig, coordinate_weights=np.array([1.0, 1.0, 0.5]), **options)
            fit = np.einsum("fk,kmi->fmi", w, rl.deltas)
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
    return Performance(weights=weights, names=rl.names, head_rotations=rotations, times=tracks.times[used],
                       indices=tracks.indices[used], neutral_index=int(tracks.indices[ok[order[0]]]),
                       lost=tracks.indices[dropped], residual=residual)
