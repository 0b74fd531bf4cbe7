"""The 3D rest shape of a face from a monocular video (thesis 4.4, Algorithm 3 first steps).

landmarks per frame -> neutral frames and the reference frame -> dense tracks from the reference
over its face mask (W, 2f x n, with missing entries) -> rigid factorisation with metric upgrade ->
a Delaunay triangulation on the reference frame. The result is a :class:`~lifelike.types.Mesh` in
the image space of the reference frame (x, y = the reference pixel, z = reconstructed depth in
pixel units), with ``pixel`` set, so the photo stages run on the reference frame unchanged.

The landmarks are factorised together with the dense tracks (extra columns of W), which gives
their 3D positions in the same frame: comparing them with the rest shape by Procrustes settles
the depth reflection that orthographic views cannot (the nose must point at the camera).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from lifelike.errors import VideoError
from lifelike.face.landmarks import IBUG68, N_LANDMARKS
from lifelike.face.regions import face_masks
from lifelike.types import Landmarks, Mesh, Photo
from lifelike.video.factorization import Factorization, factorize
from lifelike.video.flow import DenseTracks, dense_tracks
from lifelike.video.neutral import NeutralSelection, rest_shape_from_landmarks, select_neutral
from lifelike.video.procrustes import similarity_procrustes
from lifelike.video.reader import VideoFrames, read_video
from lifelike.video.tracking import Tracks, track_landmarks

__all__ = ["RestShape", "VideoReconstruction", "reconstruct_rest_shape", "rest_shape_from_video",
           "delaunay_mesh", "depth_information", "fuse_depth"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RestShape:
    """Rigid reconstruction expressed in the camera of the reference frame.

    Attributes
    ----------
    points : (n, 3) float64
        Dense points: x, y in reference-frame pixels, z in pixel units (smaller = closer).
    landmarks : (m, 3) float64
        The landmark columns reconstructed the same way.
    factorization : Factorization
        The raw factorisation (all frames given, in their order).
    flipped : bool
        Whether the depth reflection was flipped to agree with the rest shape.
    """

    points: np.ndarray
    landmarks: np.ndarray
    factorization: Factorization
    flipped: bool


def reconstruct_rest_shape(dense: np.ndarray, landmarks2d: np.ndarray, rest_shape: np.ndarray, reference: int,
                           *, robust_iterations: int = 2) -> RestShape:
    """Rigid rest shape from dense tracks plus landmark tracks (the core of :func:`rest_shape_from_video`).

    Parameters
    ----------
    dense : (f, n, 2) float
        Dense tracks of the kept (neutral) frames; NaN where missing.
    landmarks2d : (f, m, 2) float
        Landmarks of the same frames.
    rest_shape : (m, 3) float
        3D rest landmarks (image-space orientation: y down, z away from the camera) used only to
        choose the depth sign.
    reference : int
        Position of the reference frame among the ``f``.
    robust_iterations : int
        Huber passes of :func:`~lifelike.video.factorization.factorize`.

    Returns
    -------
    RestShape
    """
    n = dense.shape[1]
    fac = factorize(np.concatenate([dense, landmarks2d], axis=1), robust_iterations=robust_iterations)
    rot, s, t = fac.rotations[reference], fac.scales[reference], fac.translations[reference]
    cam = s * fac.shape @ rot.T
    cam[:, :2] += t
    lm = cam[n:]

    def fit(points):
        r, sc, tr = similarity_procrustes(rest_shape, points[None])
        return float(np.linalg.norm(sc[0] * rest_shape @ r[0].T + tr[0] - points, axis=1).mean())

    mirrored = cam.copy()
    mirrored[:, 2] = 2 * cam[:, 2].mean() - cam[:, 2]
    flipped = fit(mirrored[n:]) < fit(lm)
    if flipped:
        cam = mirrored
    cam[:, 2] -= np.median(cam[:n, 2])
    return RestShape(points=cam[:n], landmarks=cam[n:], factorization=fac, flipped=flipped)


def depth_information(fac: Factorization, reference: int, n: int) -> np.ndarray:
    """``(n,) float`` how well the views pin each point's depth (inverse variance, 1/px^2).

    A point's depth moves its image in frame ``i`` by ``s_i (R_i R_ref^T)[:2, 2]`` per unit; summed
    squared over the frames where it is observed, divided by the residual variance.
    """
    rel = fac.rotations @ np.transpose(fac.rotations[reference])
    lever = (fac.scales[:, None] / fac.scales[reference]) ** 2 * (rel[:, :2, 2] ** 2).sum(axis=1)[:, None]
    sigma2 = max(fac.rms ** 2 / 2.0, 1e-6)
    return (np.where(fac.weights[:, :n] > 0, fac.weights[:, :n], 0.0) * lever).sum(axis=0) / sigma2


def fuse_depth(depth: np.ndarray, information: np.ndarray, prior: np.ndarray, prior_sigma: float,
               pixels: np.ndarray, stride: int, smooth: float = 1.5) -> np.ndarray:
    """Depth where the views determine it, the prior's depth where they do not, smoothed.

    ``z = z_prior + G * [info (z_sfm - z_prior) / (info + 1/sigma_p^2)]``: the per-point
    minimum-variance blend of the structure-from-motion depth and the prior (both in reference
    camera pixels, offsets matched by the median), and a normalised Gaussian of ``smooth`` samples
    over the stride grid on the residual (it removes track noise, not the prior's shape).
    """
    import cv2  # noqa: PLC0415

    offset = np.median(depth - prior)
    gain = information / (information + 1.0 / prior_sigma ** 2)
    residual = gain * (depth - offset - prior)
    spread = 3.0 * 1.4826 * float(np.median(np.abs(residual - np.median(residual)))) + 1e-9
    residual = np.clip(residual, np.median(residual) - spread, np.median(residual) + spread)  # flow outliers
    if smooth > 0:
        g = (pixels // stride).astype(np.int64)
        shape = tuple(int(v) for v in g.max(axis=0)[::-1] + 1)
        grid = np.zeros(shape)
        mass = np.zeros(shape)
        grid[g[:, 1], g[:, 0]] = residual
        mass[g[:, 1], g[:, 0]] = 1.0
        k = int(2 * np.ceil(3 * smooth) + 1)
        num = cv2.GaussianBlur(grid, (k, k), smooth)
        den = cv2.GaussianBlur(mass, (k, k), smooth)
        residual = num[g[:, 1], g[:, 0]] / np.maximum(den[g[:, 1], g[:, 0]], 1e-12)
    return prior + offset + residual


def delaunay_mesh(points: np.ndarray, pixels: np.ndarray, mask: np.ndarray, stride: int) -> Mesh:
    """Delaunay triangulation of the reference pixels, kept inside the face mask (4.4).

    Triangles longer than ``1.5 * stride * sqrt(2)`` (bridging the eyes, the mouth or a concave
    outline) or whose centroid leaves the mask are removed; winding follows
    :class:`~lifelike.types.Mesh` (negative signed area in (x, y)).
    """
    xy = pixels.astype(np.float64)
    tri = Delaunay(xy).simplices.astype(np.int64)
    p = xy[tri]
    edges = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
    cen = np.round(p.mean(axis=1)).astype(np.int64)
    keep = (edges <= 1.5 * stride * np.sqrt(2) + 1e-9) & mask[cen[:, 1], cen[:, 0]]
    tri = tri[keep]
    a, b, c = (xy[tri[:, k]] for k in range(3))
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tri[area > 0] = tri[area > 0][:, [0, 2, 1]]
    return Mesh(vertices=np.asarray(points, np.float64), triangles=tri, pixel=pixels.astype(np.int64))


@dataclass(frozen=True)
class VideoReconstruction:
    """What :func:`rest_shape_from_video` returns.

    Attributes
    ----------
    mesh : Mesh
        Dense rest shape in the image space of the reference frame (``pixel`` set).
    reference : int
        Position of the reference frame in ``frames``.
    reference_index : int
        Its index in the video file.
    photo : Photo
        The reference frame's pixels, for the photo stages (detail, hair, rig).
    landmarks : Landmarks
        The reference frame's 478 landmarks.
    rejected : (k,) int64
        File indices of the frames dropped as overreacted.
    lost : (k,) int64
        File indices of the frames where no face was tracked (frames of other segments, i.e.
        other people, are neither lost nor used).
    selection : NeutralSelection
    missing_fraction : float
        Fraction of dense-track entries marked missing by the flow check.
    rms : float
        RMS reprojection residual of the factorisation (pixels).
    """

    mesh: Mesh
    reference: int
    reference_index: int
    photo: Photo
    landmarks: Landmarks
    rejected: np.ndarray
    lost: np.ndarray
    selection: NeutralSelection
    missing_fraction: float
    rms: float


def rest_shape_from_video(source, *, rest_shape: np.ndarray | None = None, step: int = 1,
                          start: float | None = None, end: float | None = None, stride: int = 2,
                          method: str = "dis", max_frames: int = 60, k: float = 3.0, max_missing: float = 0.5,
                          segment: int | None = None, tracks: Tracks | None = None,
                          prior_sigma: float = 0.02, smooth: float = 1.5) -> VideoReconstruction:
    """Reconstruct the 3D rest shape of the face in a video (thesis 4.4).

    Parameters
    ----------
    source : str, Path or VideoFrames
        The video (read with :func:`~lifelike.video.read_video` and ``step/start/end``) or frames.
    rest_shape : (68, 3) or (478, 3) float, optional
        Rest landmarks of the source model S_S(0) for the neutral-frame selection, image-space
        orientation (y down, z away); default: the performer's own rigid landmark shape.
    stride : int
        Spacing of the dense tracks on the reference frame, pixels.
    method : {"dis", "farneback"}
        Optical flow.
    max_frames : int
        At most this many neutral frames (evenly spread in time) enter the factorisation.
    k : float
        Overreaction threshold, robust sigmas (:func:`select_neutral`).
    max_missing : float
        Frames where more than this fraction of the dense tracks fail the flow check (a hand over
        the face, motion blur) are dropped.
    segment : int, optional
        Which face segment (one person, see :func:`track_landmarks`); default the longest.
    tracks : Tracks, optional
        Landmark tracks already computed for these frames.
    prior_sigma : float
        Standard deviation of the depth prior (the landmark model's depth of the reference frame)
        as a fraction of the face size; 0 = structure from motion alone (:func:`fuse_depth`).
    smooth : float
        Gaussian smoothing of the SfM-minus-prior depth, in grid samples.

    Raises
    ------
    VideoError
        Unreadable video, no face in any frame, or fewer than 3 neutral frames.
    """
    frames = source if isinstance(source, VideoFrames) else read_video(source, step=step, start=start, end=end)
    tracks = track_landmarks(frames) if tracks is None else tracks
    all_lost = frames.indices[~tracks.tracked]
    tracks = tracks.restricted(tracks.segment_mask(segment))
    rest = rest_shape_from_landmarks(tracks) if rest_shape is None else np.asarray(rest_shape, np.float64)
    sel = select_neutral(tracks, rest, k=k)
    keep = np.flatnonzero(sel.neutral)
    if keep.size < 3:
        raise VideoError(f"{frames.path or 'the video'}: only {keep.size} neutral frame(s) with a tracked face; "
                         "structure from motion needs at least 3 (use a longer clip with head motion)")
    if keep.size > max_frames:
        keep = np.unique(np.append(keep[np.linspace(0, keep.size - 1, max_frames).round().astype(int)], sel.reference))
    ref = sel.reference
    ref_lm = Landmarks(points=tracks.points[ref], box=np.concatenate([tracks.points[ref, :, :2].min(0),
                                                                      tracks.points[ref, :, :2].max(0)]),
                       confidence=1.0)
    mask = face_masks(ref_lm, frames.shape).face
    lm_cols = IBUG68 if rest.shape[0] == 68 and tracks.points.shape[1] == N_LANDMARKS else np.arange(rest.shape[0])
    dense = _unoccluded_tracks(frames, tracks, ref, mask, keep, stride, method, max_missing)
    pos = int(np.flatnonzero(dense.frames == ref)[0])
    shape = reconstruct_rest_shape(dense.points, tracks.points[dense.frames][:, lm_cols, :2], rest, pos)
    points = shape.points.copy()
    points[:, :2] = dense.pixels  # the reference frame's track is the pixel itself
    if prior_sigma > 0:
        points[:, 2] = _depth_with_prior(points[:, 2], shape, pos, dense.pixels, tracks.points[ref],
                                         prior_sigma * ref_lm.face_size, stride, smooth)
    mesh = delaunay_mesh(points, dense.pixels, mask, stride)
    logger.info("video rest shape: %d vertices, %d triangles from %d frames (reference = file frame %d), rms %.2f px",
                mesh.n_vertices, mesh.n_triangles, dense.frames.size, frames.indices[ref], shape.factorization.rms)
    return VideoReconstruction(
        mesh=mesh, reference=ref, reference_index=int(frames.indices[ref]), photo=frames.photo(ref),
        landmarks=ref_lm, rejected=frames.indices[sel.overreacted], lost=all_lost,
        selection=sel, missing_fraction=dense.missing_fraction, rms=shape.factorization.rms,
    )


def _unoccluded_tracks(frames: VideoFrames, tracks: Tracks, ref: int, mask, keep, stride: int, method: str,
                       max_missing: float) -> DenseTracks:
    """Dense tracks of the face's pixels over the frames ``keep``, without the frames where more
    than ``max_missing`` of them fail the flow check (a hand over the face, motion blur)."""
    dense = dense_tracks(frames.pixels, tracks.points[:, :, :2], ref, mask, keep, stride=stride, method=method)
    occluded = np.isnan(dense.points[..., 0]).mean(axis=1) > max_missing
    if occluded.any():
        logger.warning("%d frame(s) dropped: more than %.0f%% of the face failed the flow check there "
                       "(occluded or blurred; file frames %s)", int(occluded.sum()), 100 * max_missing,
                       ", ".join(map(str, frames.indices[dense.frames[occluded]])))
        dense = DenseTracks(pixels=dense.pixels, points=dense.points[~occluded], frames=dense.frames[~occluded])
    if dense.frames.size < 3:
        raise VideoError(f"{frames.path or 'the video'}: fewer than 3 frames with a trackable face surface; "
                         "use a clip where the face is not covered")
    return dense


def _depth_with_prior(depth, shape, pos: int, pixels, reference_landmarks, sigma: float, stride: int, smooth: float):
    """The SfM depth fused with the depth prior (:func:`fuse_depth`): the landmark model's own
    depth of the reference frame, piecewise linear between the landmarks."""
    from lifelike.video.flow import landmark_warp_matrix  # noqa: PLC0415

    lm_ref = reference_landmarks
    prior = landmark_warp_matrix(lm_ref[:, :2], pixels.astype(np.float64)) @ lm_ref[:, 2]
    info = depth_information(shape.factorization, pos, pixels.shape[0])
    return fuse_depth(depth, info, prior, sigma, pixels, stride, smooth)
