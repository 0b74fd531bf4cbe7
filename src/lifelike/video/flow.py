"""Dense 2D trajectories from the reference frame (thesis 4.4: optical flow -> measurement matrix W).

Flow straight from the reference frame to a distant frame fails when the head has turned, and
chaining frame-to-frame flow drifts. So each frame is first brought close to the reference by the
piecewise-affine warp that the landmarks define (the landmark Delaunay mesh of the reference frame,
moved to the frame's landmarks), and the optical flow only has to find the small residual motion
that the landmarks miss. A forward-backward check on the residual flow marks tracks that are
occluded or unreliable as *missing* (NaN), which the factorisation handles.

Method choice (``docs/design/video.md``, "Flow"; ``benchmarks/video_sfm.py``): OpenCV's DIS and Farneback are
measured on known warps of a frame of the shared clip.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, cKDTree

__all__ = ["DenseTracks", "dense_tracks", "landmark_warp_matrix", "optical_flow", "FLOW_METHODS"]

logger = logging.getLogger(__name__)

FLOW_METHODS = ("dis", "farneback")


@dataclass(frozen=True)
class DenseTracks:
    """Trajectories of the reference frame's face pixels.

    Attributes
    ----------
    pixels : (n, 2) int64
        ``(col, row)`` of each tracked pixel in the reference frame.
    points : (f, n, 2) float64
        Its image position in each frame; NaN where the track failed the consistency check.
    frames : (f,) int64
        Positions (into the frame axis of the video) of the frames tracked.
    """

    pixels: np.ndarray
    points: np.ndarray
    frames: np.ndarray

    @property
    def missing_fraction(self) -> float:
        return float(np.isnan(self.points[..., 0]).mean())


def landmark_warp_matrix(landmarks2d: np.ndarray, query: np.ndarray) -> sp.csr_matrix:
    """Sparse ``(q, m)`` matrix interpolating landmark values at query points, piecewise-linearly.

    Barycentric weights on the Delaunay triangulation of ``landmarks2d (m, 2)``; queries outside it
    take the nearest landmark's value. ``B @ displacement (m, 2)`` is the landmark warp.
    """
    tri = Delaunay(landmarks2d)
    simplex = tri.find_simplex(query)
    inside = simplex >= 0
    q = query.shape[0]
    rows = np.repeat(np.arange(q), 3)
    cols = np.zeros((q, 3), np.int64)
    vals = np.zeros((q, 3))
    s = simplex[inside]
    trans = tri.transform[s]
    b2 = np.einsum("qij,qj->qi", trans[:, :2], query[inside] - trans[:, 2])
    vals[inside] = np.concatenate([b2, 1 - b2.sum(axis=1, keepdims=True)], axis=1)
    cols[inside] = tri.simplices[s]
    if (~inside).any():
        _, nearest = cKDTree(landmarks2d).query(query[~inside])
        cols[~inside, 0] = nearest
        vals[~inside, 0] = 1.0
    return sp.csr_matrix((vals.ravel(), (rows, cols.ravel())), shape=(q, landmarks2d.shape[0]))


def optical_flow(first: np.ndarray, second: np.ndarray, method: str = "dis") -> np.ndarray:
    """Dense flow ``(h, w, 2) float32`` from gray ``first`` to gray ``second`` (uint8 images).

    ``first(x) ~ second(x + flow(x))``. ``method``: ``"dis"`` (OpenCV DIS, medium preset with
    variational refinement) or ``"farneback"``.
    """
    import cv2  # noqa: PLC0415

    if method == "dis":
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        return dis.calc(first, second, None)
    if method == "farneback":
        return cv2.calcOpticalFlowFarneback(first, second, None, 0.5, 4, 21, 5, 7, 1.5, 0)
    raise ValueError(f"unknown flow method {method!r}; use one of {FLOW_METHODS}")


def _gray(rgb: np.ndarray) -> np.ndarray:
    import cv2  # noqa: PLC0415

    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _sample(field: np.ndarray, xy: np.ndarray) -> np.ndarray:
    import cv2  # noqa: PLC0415

    m = xy.astype(np.float32).reshape(-1, 1, 2)
    out = cv2.remap(field, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(xy.shape[0], -1)


def dense_tracks(pixels: np.ndarray, landmarks2d: np.ndarray, reference: int, mask: np.ndarray,
                 frames: np.ndarray | None = None, *, stride: int = 2, method: str = "dis",
                 max_error: float = 1.0) -> DenseTracks:
    """Track every ``stride``-th face pixel of the reference frame through the other frames.

    Parameters
    ----------
    pixels : (F, h, w, 3) uint8
        Video frames (:attr:`VideoFrames.pixels`).
    landmarks2d : (F, m, 2) float
        Landmarks of each frame (NaN in frames that were not tracked).
    reference : int
        Position of the reference frame.
    mask : (h, w) bool
        Face mask of the reference frame (where to sample tracks).
    frames : (f,) int, optional
        Which frames to track (default: all tracked ones); the reference is always included.
    stride : int
        Sample spacing in pixels.
    method : {"dis", "farneback"}
    max_error : float
        Forward-backward disagreement (pixels) above which a track is marked missing.

    Returns
    -------
    DenseTracks
    """
    import cv2  # noqa: PLC0415

    h, w = mask.shape
    ok = np.isfinite(landmarks2d).all(axis=(1, 2))
    frames = np.flatnonzero(ok) if frames is None else np.asarray(frames, np.int64)
    if reference not in frames:
        frames = np.sort(np.append(frames, reference))
    grid = np.zeros_like(mask)
    grid[::stride, ::stride] = True
    rows, cols = np.nonzero(mask & grid)
    samples = np.stack([cols, rows], axis=1).astype(np.int64)
    ref_lm = landmarks2d[reference]
    yy, xx = np.mgrid[0:h, 0:w]
    all_xy = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(np.float64)
    warp = landmark_warp_matrix(ref_lm, all_xy)
    ref_gray = _gray(pixels[reference])
    out = np.full((frames.size, samples.shape[0], 2), np.nan)
    for k, i in enumerate(frames):
        if i == reference:
            out[k] = samples
            continue
        disp = (warp @ (landmarks2d[i] - ref_lm)).reshape(h, w, 2).astype(np.float32)
        map_xy = disp + np.stack([xx, yy], axis=2).astype(np.float32)
        warped = cv2.remap(_gray(pixels[i]), map_xy[..., 0], map_xy[..., 1], cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
        fwd = optical_flow(ref_gray, warped, method)
        bwd = optical_flow(warped, ref_gray, method)
        r = fwd[rows, cols].astype(np.float64)
        moved = samples + r
        back = _sample(bwd, moved)
        bad = np.linalg.norm(r + back, axis=1) > max_error
        bad |= (moved[:, 0] < 0) | (moved[:, 0] > w - 1) | (moved[:, 1] < 0) | (moved[:, 1] > h - 1)
        pos = _sample(map_xy, moved)
        pos[bad] = np.nan
        out[k] = pos
    tracks = DenseTracks(pixels=samples, points=out, frames=frames)
    logger.info("dense tracks: %d pixels x %d frames (%s, stride %d), %.1f%% missing",
                samples.shape[0], frames.size, method, stride, 100 * tracks.missing_fraction)
    return tracks
