"""How the landmark detector sees a rig: its rest landmarks, each blendshape's landmark basis and
the detector's response to head rotation, all *measured* on renderings of the rig (thesis 4.7).

The rig is rendered at rest, with each blendshape, and at rest under a few head rotations, and
the same detector that tracks the performer runs on every rendering (:func:`rig_landmarks`). The
last set is the detector's "pose noise": under 10 degrees of yaw a neutral face's brow landmarks
move as much as a brow raise does, so :func:`~lifelike.video.performance.capture_performance`
whitens the displacements by it instead of reading a head turn as a frown.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.cache import cache_dir, cached_arrays
from lifelike.errors import TemplateError, VideoError
from lifelike.video.posemodel import wide_grid
from lifelike.video.procrustes import similarity_procrustes
from lifelike.video.reader import VideoFrames
from lifelike.video.render import YUP_FLIP
from lifelike.video.tracking import track_landmarks

__all__ = ["RigLandmarks", "rig_landmarks", "calibration_poses", "align_to_neutral"]

logger = logging.getLogger(__name__)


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
        The same for the rest face on a grid of head poses over the whole range a performer
        turns (every 5 degrees of yaw and pitch over +-65 / +-35 by default,
        :func:`~lifelike.video.posemodel.wide_grid`), where the detector's non-rigid response is
        larger and depends on the pose.
    wide_rotations : (n, 3, 3) float64, optional
        The head rotation the alignment found in each of those renderings, as the rotation from
        :attr:`rest` (rig space) to the rendering's landmarks: where a performer's frame lies among
        them (:func:`~lifelike.video.posemodel.pose_offsets`).
    wide_poses : (n, 2) float64, optional
        The nominal head pose (yaw, pitch in degrees, Y-up ``"yxz"`` Euler angles, roll 0) each of
        those renderings was made at: the grid the residuals are interpolated on. The found
        rotations fold beyond 45 degrees of yaw (two poses 10 degrees of pitch apart read alike).
    jitter_residuals : (n, 478, 3) float64, optional
        What the detector reports for the rest face at some grid poses when the rendering is only
        moved by a fraction of a pixel, minus :attr:`wide_residuals` at the same pose: the detector's
        jitter, which the grid's interpolation cannot know (:func:`_measure_jitter`).
    jitter_poses : (n, 2) float64, optional
        Their nominal poses (as :attr:`wide_poses`).
    posed_names : tuple of str
        Blendshapes whose landmark response is also measured under head rotation (default none).
    posed_deltas : (n, P, 478, 3) float64, optional
        Their response on a grid of ``n`` head poses, a slope like :attr:`deltas` (the rendering with
        the shape minus the rest rendering at the same pose, both aligned like :attr:`deltas`): the
        detector reports a blink at 15 degrees of yaw with a cosine of 0.46 to the frontal one.
    posed_rotations : (n, 3, 3) float64, optional
        The rest rendering's rotation at each of those poses (as :attr:`wide_rotations`).
    """

    rest: np.ndarray
    deltas: np.ndarray
    names: tuple[str, ...]
    pose_residuals: np.ndarray | None = None
    wide_residuals: np.ndarray | None = None
    wide_rotations: np.ndarray | None = None
    wide_poses: np.ndarray | None = None
    jitter_residuals: np.ndarray | None = None
    jitter_poses: np.ndarray | None = None
    posed_names: tuple[str, ...] = ()
    posed_deltas: np.ndarray | None = None
    posed_rotations: np.ndarray | None = None

    def select(self, names) -> "RigLandmarks":
        """The same measurement for a rig holding only the blendshapes ``names`` (in that order):
        each basis vector and the pose residuals are measured shape by shape, so this is what
        :func:`rig_landmarks` returns for that smaller rig, without its renderings."""
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise TemplateError(f"the rig's landmark basis has no blendshape {', '.join(missing)}",
                                parameters=("names",))
        keep = [index[n] for n in names]
        posed = [j for j, n in enumerate(self.posed_names) if n in names]
        if self.posed_deltas is None or not posed:
            return replace(self, deltas=self.deltas[keep], names=tuple(names), posed_names=(), posed_deltas=None,
                           posed_rotations=None)
        return replace(self, deltas=self.deltas[keep], names=tuple(names), posed_deltas=self.posed_deltas[:, posed],
                       posed_names=tuple(self.posed_names[j] for j in posed))


def rig_arrays(rig, yup: bool | None):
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
                  pose_samples: int = 48, pose_extent=(30.0, 15.0, 8.0), wide_step: float = 5.0,
                  wide_extent=(65.0, 35.0), jitter_step: float | None = None, posed_shapes=(), posed_step: float = 10.0,
                  posed_extent=(60.0, 30.0), cache: bool | str | os.PathLike = True) -> RigLandmarks:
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
        +-30/15/8 degrees beat 24 over +-20/12/6 and every other set measured (docs/design/video.md, "Pose whitening").
    wide_step, wide_extent :
        More rest renderings on a grid of yaw x pitch (roll 0) every ``wide_step`` degrees over
        ``+-wide_extent`` (default 5 over +-65 / +-35: 405 renderings; 0: none):
        :attr:`RigLandmarks.wide_residuals` and ``wide_rotations``, interpolated at each frame's
        pose (:func:`capture_performance` ``pose_model="wide"``). A 10-degree grid left false weights
        up to 0.27 on a neutral head turning +-60 degrees, the 5-degree one 0.13 (docs/design/video.md).
    jitter_step : float, optional
        Two more rest renderings, moved by under half a pixel, at each pose of a grid this many
        degrees apart within the wide grid's +-60 / +-30 (default 3 ``wide_step``: 15, 90 renderings; 0: none):
        :attr:`RigLandmarks.jitter_residuals`, samples of the whitening near each frame's pose.
    posed_shapes, posed_step, posed_extent :
        Blendshapes also rendered, at the weights ``amount``, every ``posed_step`` degrees of yaw x pitch over
        ``+-posed_extent`` (:attr:`RigLandmarks.posed_deltas`, :func:`~lifelike.video.posemodel.posed_basis`;
        blinks under +-60 degree turns: docs/design/video.md, "Pose whitening"). Default: none.
    cache : bool or path
        Keep the result in ``$XDG_CACHE_HOME/lifelike/rig-landmarks`` (or this folder), keyed by a hash
        of the rig's arrays, these parameters and the detector's version (~550 renderings take minutes,
        and a rig is usually driven by many videos). ``False``: always build.

    Raises
    ------
    TemplateError
        No face is found on the rig's frontal rendering.
    """
    rest, names, deltas, yup = rig_arrays(rig, yup)
    amounts = np.atleast_1d(np.asarray(amount, np.float64))
    if amounts.size == 0 or np.any(amounts == 0):
        raise ValueError("amount must hold non-zero blendshape weights")
    lm_box = getattr(rig, "landmarks", None)
    settings = (amounts, width, height, pose_samples, np.asarray(pose_extent, np.float64), float(wide_step),
                np.asarray(wide_extent, np.float64))
    posed = tuple(n for n in posed_shapes if n in names) if posed_step > 0 else ()
    jitter_step = 3.0 * float(wide_step) if jitter_step is None else float(jitter_step)

    def build() -> dict[str, np.ndarray]:
        found = _measure_rig_landmarks(rest, names, deltas, yup, lm_box, *settings)
        arrays = {key: getattr(found, key) for key in ("rest", "deltas", "pose_residuals", "wide_residuals",
                                                      "wide_rotations", "wide_poses") if getattr(found, key) is not None}
        if jitter_step > 0 and found.wide_poses is not None:
            arrays.update(_measure_jitter(rest, yup, lm_box, width, height, found.wide_poses, found.wide_residuals,
                                          jitter_step, np.minimum(np.asarray(wide_extent, np.float64), (60.0, 30.0))))
        posed_arrays = _measure_posed(rest, names, deltas, yup, lm_box, width, height, posed, posed_step,
                                      posed_extent, found.rest, amounts) if posed else {}
        return dict(arrays, names=np.array(names, dtype=str), **posed_arrays)

    if cache is False:
        arrays = build()
    else:
        folder = Path(cache) if cache is not True else cache_dir() / "rig-landmarks"
        posed_settings = (np.array(posed, dtype=str), float(posed_step), np.asarray(posed_extent, np.float64))
        key = _rig_key(rest, names, deltas, yup, lm_box,
                       settings + (float(jitter_step),) + (posed_settings if posed else ()))
        arrays = cached_arrays(folder / f"{key}.npz", build, "the rig's landmark basis")
    return RigLandmarks(rest=arrays["rest"], deltas=arrays["deltas"], names=names,
                        pose_residuals=arrays.get("pose_residuals"), wide_residuals=arrays.get("wide_residuals"),
                        wide_rotations=arrays.get("wide_rotations"), wide_poses=arrays.get("wide_poses"),
                        jitter_residuals=arrays.get("jitter_residuals"), jitter_poses=arrays.get("jitter_poses"),
                        posed_names=tuple(str(n) for n in arrays.get("posed_names", ())),
                        posed_deltas=arrays.get("posed_deltas"), posed_rotations=arrays.get("posed_rotations"))


# bump when the measurement below changes what it returns for the same rig
_RIG_LANDMARKS_VERSION = "rig-landmarks-7"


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
                           pose_extent, wide_step=0.0, wide_extent=(65.0, 35.0)) -> RigLandmarks:
    """:func:`rig_landmarks` without its cache: render, detect, fit the slopes."""
    flip, v0, frame, colours, centre, to_rig = _rig_view(rest, yup, lm_box, width, height)
    wide = wide_grid(wide_step, wide_extent)
    poses = np.concatenate([calibration_poses(pose_samples, pose_extent), wide])
    rotations = Rotation.from_euler("yxz", poses, degrees=True).as_matrix()
    shapes = [v0] + [v0 + a * d * flip for d in deltas for a in amounts]
    shapes += [(v0 - centre) @ r.T + centre for r in rotations]
    points = _detect_renderings(shapes, rest.triangles, frame, colours)
    if not np.isfinite(points[0]).all():
        raise TemplateError("no face found on a frontal rendering of the rig; it cannot be driven")
    n = len(shapes)
    p0 = points[0]
    seen = np.isfinite(points[1:]).all(axis=(1, 2))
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
    for first, count in ((k * na, pose_samples), (k * na + pose_samples, len(wide))):
        turned = seen[first : first + count]
        if turned.size and not turned.all():
            logger.info("rig landmarks: no face on %d of %d turned renderings; left out", int((~turned).sum()), turned.size)
        picked = np.flatnonzero(turned) + first
        rotations = align_to_neutral(points[1:][picked], rest_rig)[1] if picked.size else None
        sets.append((response[picked] if picked.size else None, rotations))
    kept = np.flatnonzero(seen[k * na + pose_samples :]) if len(wide) else np.zeros(0, np.int64)
    return RigLandmarks(rest=rest_rig, deltas=basis, names=names, pose_residuals=sets[0][0],
                        wide_residuals=sets[1][0], wide_rotations=sets[1][1],
                        wide_poses=wide[kept, :2] if kept.size else None)


def _measure_jitter(rest, yup, lm_box, width, height, wide_poses, wide_residuals, step=15.0, extent=(60.0, 30.0),
                    draws=2) -> dict:
    """``jitter_residuals (n, 478, 3)``, ``jitter_poses (n, 2)``: how far a *tracked* frame of the
    rig's rest face strays from the grid (:attr:`RigLandmarks.wide_residuals` interpolated at its
    pose, :func:`~lifelike.video.posemodel.grid_interpolated`). The rig is turned through ``draws`` poses
    near each pose of a ``step``-degree grid (within half a grid step, fixed seed), row by row like a
    head sweeping from side to side, each rendering moved by under half a pixel and scaled by under
    1 %, and followed by the tracker as a performer's video is (each frame's region from the
    previous frame's landmarks). Under a turn a fraction of a pixel or of a degree moves the
    detector's points as much as 5 degrees of pose do: noise the grid's interpolation cannot know."""
    from lifelike.video.posemodel import grid_interpolated  # noqa: PLC0415
    from lifelike.video.render import Framing, render_frontal  # noqa: PLC0415

    flip, v0, frame, colours, centre, to_rig = _rig_view(rest, yup, lm_box, width, height)
    rows = wide_grid(step, extent)[:, :2].reshape(-1, int(round(2 * extent[1] / step)) + 1, 2)
    path = np.concatenate([row[::-1] if i % 2 else row for i, row in enumerate(np.transpose(rows, (1, 0, 2)))])
    rng = np.random.default_rng(0)
    poses = np.repeat(path, draws, axis=0)
    poses = np.clip(poses + rng.uniform(-0.5, 0.5, poses.shape) * np.median(np.diff(np.unique(wide_poses[:, 0]))),
                    wide_poses.min(axis=0), wide_poses.max(axis=0))
    pixels = []
    for r in Rotation.from_euler("yx", poses, degrees=True).as_matrix():
        moved = Framing(frame.scale * (1.0 + rng.uniform(-0.01, 0.01)),
                        frame.offset + np.append(rng.uniform(-0.5, 0.5, 2), 0.0), width, height)
        pixels.append(render_frontal((v0 - centre) @ r.T + centre, rest.triangles, moved, colours))
    clip = VideoFrames(pixels=np.stack(pixels), times=np.arange(float(len(pixels))),
                       indices=np.arange(len(pixels), dtype=np.int64), fps=1.0, path="rig renderings")
    p0 = _detect_renderings([v0], rest.triangles, frame, colours)[0]
    try:
        tracks = track_landmarks(clip, flow=False)
    except VideoError:
        return {}
    seen = tracks.tracked & np.isfinite(tracks.points).all(axis=(1, 2))
    if not seen.any():
        return {}
    aligned, _ = align_to_neutral(tracks.points[seen], p0)
    return dict(jitter_residuals=to_rig(aligned - p0) - grid_interpolated(wide_poses, wide_residuals, poses[seen]),
                jitter_poses=poses[seen])


def _rig_view(rest, yup, lm_box, width, height):
    """How the rig is rendered for the detector: ``flip`` (rig -> Y up), the Y-up rest vertices,
    the fixed framing, the painted colours, the centre the head turns about, and ``to_rig``
    (screen displacements -> rig space)."""
    from lifelike.video.render import face_colours, framing  # noqa: PLC0415

    flip = np.ones(3) if yup else YUP_FLIP
    v0 = rest.vertices * flip
    # A rig on a photo (image space) has only the face: frame the whole mesh then.
    box = v0 if lm_box is None else np.asarray(lm_box) * flip
    frame = framing(box, width, height, fill=0.9 if lm_box is None else 0.8)
    colours = face_colours(v0, np.asarray(lm_box) * flip) if lm_box is not None else None
    to_rig = frame.to_model if yup else (lambda d: frame.to_model(d) * YUP_FLIP)
    return flip, v0, frame, colours, v0.mean(axis=0), to_rig


def _measure_posed(rest, names, deltas, yup, lm_box, width, height, posed, step, extent, rest_rig,
                   amounts=(1.0,)) -> dict:
    """``posed_deltas (n, P, 478, 3)``: the response of the blendshapes ``posed`` on the pose grid,
    the slope through 0 over ``amounts`` like the basis (each rendering with the shape minus the
    rest one at the same pose, both aligned to the frontal rest), ``posed_rotations (n, 3, 3)``: the
    rest rendering's rotation at each pose, and ``posed_names``; poses where the detector misses any
    rendering are left out."""
    flip, v0, frame, colours, centre, to_rig = _rig_view(rest, yup, lm_box, width, height)
    rotations = Rotation.from_euler("yxz", wide_grid(step, extent), degrees=True).as_matrix()
    amounts = np.asarray(amounts, np.float64)
    faces = [v0] + [v0 + a * deltas[names.index(n)] * flip for n in posed for a in amounts]
    shapes = [v0] + [(v - centre) @ r.T + centre for r in rotations for v in faces]
    points = _detect_renderings(shapes, rest.triangles, frame, colours)
    blocks = points[1:].reshape((len(rotations), len(faces)) + points.shape[1:])
    seen = np.isfinite(blocks).all(axis=(1, 2, 3))
    if not seen.any():
        raise TemplateError("no face found on any turned rendering of the rig", parameters=("posed_shapes",))
    if not seen.all():
        logger.info("rig landmarks: no face at %d of %d posed-shape poses; left out", int((~seen).sum()), seen.size)
    aligned, _ = align_to_neutral(blocks[seen].reshape((-1,) + points.shape[1:]), points[0])
    response = to_rig(aligned - points[0]).reshape((int(seen.sum()), len(faces)) + points.shape[1:])
    moved = (response[:, 1:] - response[:, :1]).reshape((len(response), len(posed), amounts.size) + points.shape[1:])
    # the detector is far from linear in the weight under a turn (a half blink is not half a blink)
    slope = np.einsum("a,kpami->kpmi", amounts, moved) / float((amounts * amounts).sum())
    return dict(posed_deltas=slope, posed_names=np.array(posed, dtype=str),
                posed_rotations=align_to_neutral(blocks[seen, 0], rest_rig)[1])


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
