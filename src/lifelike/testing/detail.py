"""Synthetic scenes with known wrinkles: the ground truth of the detail benchmarks and tests.

The thesis's Table 2.1 protocol: a smooth, furrow-free face surface (the coarse input), known furrows added to it
(forehead lines, crow's feet, nasolabial folds, a scar: curves with known width and depth), rendered
with Eq. (2.1) under second-order SH light and a *textured* skin albedo (pores, freckles, moles:
texture that must not turn into geometry). The furrows are rendered supersampled, from their
analytic profile, so the solver's own finite differences are not what made the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from lifelike.detail._shading import gradients_from_normals, normals_from_gradients
from lifelike.face.coarse import surface_from_mesh
from lifelike.render.raster import vertex_normals
from lifelike.render.sh import directional_light, sh_basis
from lifelike.testing.faces import skin_albedo, to_image_space
from lifelike.types import FaceMasks, Mesh, PixelSurface

__all__ = ["Furrow", "furrow_field", "face_furrows", "portrait_lights", "render_detail_scene", "DetailScene",
           "masks_from_ibug68", "ict_detail_scene"]


@dataclass(frozen=True)
class Furrow:
    """One planted furrow: a Gaussian valley along a curve.

    Attributes
    ----------
    name : str
    points : (m, 2) float64
        Centre line in image space ``(x, y)``, densely sampled (<= 1 px apart is best).
    depth : float
        Depth at the middle of the curve, pixel units (positive = into the skin). It tapers to 0
        at both ends as ``sin(pi t)^0.5``.
    width : float
        Standard deviation of the cross profile, pixels.
    """

    name: str
    points: np.ndarray
    depth: float
    width: float


def _curve(p0, p1, bulge: float, n: int | None = None) -> np.ndarray:
    """A quadratic Bezier from ``p0`` to ``p1`` whose middle is pushed ``bulge`` (fraction of length) sideways."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    mid = 0.5 * (p0 + p1) + bulge * length * np.array([-d[1], d[0]]) / max(length, 1e-9)
    n = n or max(int(2 * length), 8)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * mid + t**2 * p1


def furrow_field(furrows, shape: tuple[int, int], *, scale: float = 1.0, origin: tuple[int, int] = (0, 0)):
    """Rasterise furrows into a displacement image.

    Parameters
    ----------
    furrows : sequence of Furrow
    shape : (h, w)
        Output size; furrow coordinates are multiplied by ``scale`` first (supersampling).
    origin : (row, col)
        Grid coordinates of the output's first pixel (a window of a larger grid).

    Returns
    -------
    dz : (h, w) float64
        Displacement (sum of the furrows), pixel units of the *output* grid.
    label : (h, w) int64
        Index of the furrow whose valley dominates each pixel (within 2.5 widths), -1 elsewhere.
    """
    h, w = shape
    yy, xx = np.mgrid[origin[0]:origin[0] + h, origin[1]:origin[1] + w]
    grid = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(float)
    dz = np.zeros(h * w)
    best = np.zeros(h * w)
    label = np.full(h * w, -1, np.int64)
    for k, f in enumerate(furrows):
        pts = f.points * scale + 0.5 * (scale - 1.0)  # fine pixel centres, see render_detail_scene
        width = f.width * scale
        lo, hi = pts.min(axis=0) - 4 * width, pts.max(axis=0) + 4 * width
        near = np.all((grid >= lo) & (grid <= hi), axis=1)
        dist, idx = cKDTree(pts).query(grid[near])
        t = idx / max(len(pts) - 1, 1)
        depth = f.depth * scale * np.sqrt(np.sin(np.pi * t))
        v = depth * np.exp(-0.5 * (dist / width) ** 2)
        dz[near] += v
        inside = (dist <= 2.5 * width) & (v > best[near])
        sel = np.flatnonzero(near)[inside]
        label[sel] = k
        best[sel] = v[inside]
    return dz.reshape(h, w), label.reshape(h, w)


def face_furrows(lm68: np.ndarray, *, px_per_mm: float) -> list[Furrow]:
    """Typical age furrows placed from iBUG-68 landmarks in image space.

    Three forehead lines, two crow's feet per eye, both nasolabial folds and a cheek scar: 10
    furrows, sizes in millimetres (forehead 0.5-0.7 mm deep, 1.2 mm wide; nasolabial 1.2 mm deep,
    2.2 mm wide; crow's feet 0.35 mm deep, 0.8 mm wide; scar 0.5 mm deep, 0.7 mm wide).
    """
    lm = np.asarray(lm68, float)[:, :2]
    mm = px_per_mm
    brow_l, brow_r = lm[17:22], lm[22:27]
    brow_top = min(brow_l[:, 1].min(), brow_r[:, 1].min())
    x0, x1 = brow_l[:, 0].min(), brow_r[:, 0].max()
    cx = 0.5 * (x0 + x1)
    half = 0.42 * (x1 - x0)
    out: list[Furrow] = []
    # the lowest line 11 mm above the brows' top landmark: the brow band (12 mm tall, as the real
    # pipeline's MediaPipe brow polygon plus margin) must not cover it (at 7 mm, 35 % of it lay
    # under the band, where no detector may look in a photo: brow hair)
    for i, (dy, depth) in enumerate([(13, 0.7), (21, 0.6), (29, 0.5)]):
        y = brow_top - dy * mm
        out.append(Furrow(f"forehead_{i}", _curve((cx - half, y + 2 * mm), (cx + half, y + 2 * mm), 0.05), depth * mm, 1.2 * mm))
    for side, corner, sign in (("right", lm[36], -1.0), ("left", lm[45], 1.0)):
        base = corner + np.array([sign * 4.0 * mm, 0.0])
        for j, ang in enumerate((-25.0, 20.0)):
            a = np.deg2rad(ang)
            end = base + 12 * mm * np.array([sign * np.cos(a), np.sin(a)])
            out.append(Furrow(f"crows_feet_{side}_{j}", _curve(base, end, 0.04 * sign), 0.35 * mm, 0.8 * mm))
    for side, ala, mouth, sign in (("right", lm[31], lm[48], -1.0), ("left", lm[35], lm[54], 1.0)):
        start = ala + np.array([sign * 3 * mm, -1 * mm])
        end = mouth + np.array([sign * 5 * mm, 8 * mm])
        # the fold curves around the mouth, away from it (bulging toward the lips crossed them)
        out.append(Furrow(f"nasolabial_{side}", _curve(start, end, -0.08 * sign), 1.2 * mm, 2.2 * mm))
    cheek = 0.5 * (lm[2] + lm[31])
    out.append(Furrow("scar", _curve(cheek + np.array([-6, -9]) * mm, cheek + np.array([3, 7]) * mm, 0.03), 0.5 * mm, 0.7 * mm))
    return out


def portrait_lights() -> dict[str, np.ndarray]:
    """Three SH lights (3, 9): an ambient term plus one distant key light each.

    ``key_left`` and ``key_right`` come from above the camera at 40-50 degrees (portrait key
    lights), ``soft_front`` nearly frontal with more ambient (the hardest: a frontal light shows
    furrows only through the curvature of the coarse surface).
    """
    return {
        "key_left": directional_light((-0.55, -0.5, -0.67), colour=(0.75, 0.72, 0.69), ambient=(0.25, 0.24, 0.23)),
        "key_right": directional_light((0.5, -0.6, -0.62), colour=(0.68, 0.70, 0.72), ambient=0.3),
        "soft_front": directional_light((-0.2, -0.25, -0.95), colour=0.55, ambient=0.45),
    }


def render_detail_scene(p0: np.ndarray, q0: np.ndarray, mask: np.ndarray, furrows, albedo: np.ndarray,
                        coefficients: np.ndarray, rng: np.random.Generator, *, supersample: int = 2,
                        noise: float = 0.004, block: int = 128):
    """Render Eq. (2.1) of the coarse surface plus furrows, supersampled, with sensor noise.

    Parameters
    ----------
    p0, q0 : (h, w) float
        Gradients of the smooth coarse surface (from its normals).
    mask : (h, w) bool
        Where the surface covers.
    furrows : sequence of Furrow
    albedo : (h, w, 3) float
    coefficients : (3, 9) float
    rng : numpy.random.Generator
        Sensor noise.
    supersample : int
        Fine samples per pixel side; the furrow's slopes are evaluated on the fine grid.
    block : int
        Rows rendered at a time (bounds the memory at 4 MP).

    Returns
    -------
    image : (h, w, 3) float32
        The rendered photo, quantised to 8 bits; 0.5 grey outside ``mask``.
    dz : (h, w) float64
        The true displacement at the output resolution.
    label : (h, w) int64
        Furrow label per pixel (see :func:`furrow_field`).
    """
    h, w = mask.shape
    s = int(supersample)
    image = np.empty((h, w, 3))
    rep = lambda a: np.repeat(np.repeat(a, s, axis=0), s, axis=1)
    for r0 in range(0, h, block):
        r1 = min(r0 + block, h)
        # one fine row of margin each side so np.gradient is central inside the block
        fine, _ = furrow_field(furrows, ((r1 - r0) * s + 2, w * s), scale=s, origin=(r0 * s - 1, 0))
        gy, gx = np.gradient(fine)
        gy, gx = gy[1:-1], gx[1:-1]
        n = normals_from_gradients(rep(p0[r0:r1]) + gx, rep(q0[r0:r1]) + gy)
        img_hi = rep(albedo[r0:r1].astype(float)) * (sh_basis(n) @ np.asarray(coefficients, float).T)
        image[r0:r1] = img_hi.reshape(r1 - r0, s, w, s, 3).mean(axis=(1, 3))
    image = image + noise * rng.standard_normal(image.shape)
    image = np.round(np.clip(image, 0, 1) * 255) / 255
    image[~mask] = 0.5
    dz, label = furrow_field(furrows, (h, w))
    return image.astype(np.float32), dz, label


@dataclass(frozen=True)
class DetailScene:
    """A rendered face with planted furrows and its ground truth.

    Attributes
    ----------
    image : (h, w, 3) float32
    surface : PixelSurface
        The furrow-free coarse surface (the stage's input).
    masks : FaceMasks
        From the face's iBUG-68 landmarks.
    coefficients : (3, 9) float64
        The true light.
    albedo : (h, w, 3) float32
        The true albedo.
    dz : (h, w) float64
        True displacement (pixel units).
    labels : (h, w) int64
        True furrow per pixel (valley and rims), -1 elsewhere.
    furrows : tuple of Furrow
    px_per_mm : float
    mesh : Mesh
        The coarse image-space mesh.
    """

    image: np.ndarray
    surface: PixelSurface
    masks: FaceMasks
    coefficients: np.ndarray
    albedo: np.ndarray
    dz: np.ndarray
    labels: np.ndarray
    furrows: tuple
    px_per_mm: float
    mesh: Mesh


def masks_from_ibug68(lm68: np.ndarray, face: np.ndarray, *, brow_px: float = 6.0) -> FaceMasks:
    """Region masks of :class:`FaceMasks` from iBUG-68 points (for synthetic faces)."""
    shape = face.shape

    def poly(idx) -> np.ndarray:
        out = np.zeros(shape, np.uint8)
        cv2.fillPoly(out, [np.round(lm68[idx, :2]).astype(np.int32)], 1)
        return out.astype(bool)

    eyes = poly(list(range(36, 42))) | poly(list(range(42, 48)))
    mouth = poly(list(range(60, 68)))
    lips = poly(list(range(48, 60))) & ~mouth
    brows = np.zeros(shape, np.uint8)
    for idx in (range(17, 22), range(22, 27)):
        cv2.polylines(brows, [np.round(lm68[list(idx), :2]).astype(np.int32)], False, 1, int(max(2 * brow_px, 1)))
    brows = brows.astype(bool)
    return FaceMasks(face=face & ~eyes & ~mouth, eyes=eyes, mouth=mouth, brows=brows, lips=lips)


def ict_detail_scene(model, vertices: np.ndarray, size: int, coefficients: np.ndarray, rng: np.random.Generator,
                     *, face_fraction: float = 0.55) -> DetailScene:
    """An ICT-FaceKit face at ``size x size`` pixels with :func:`face_furrows` planted and rendered.

    Parameters
    ----------
    model : lifelike.testing.faces.IctModel
    vertices : (n, 3) float
        Model-space vertices (the neutral or a sampled identity).
    size : int
        Image side in pixels (1000 = 1 MP).
    coefficients : (3, 9) float
    rng : numpy.random.Generator
        Albedo texture and sensor noise.
    """
    face_v = np.arange(model.face_vertices)
    img_v, scale = to_image_space(vertices, size, size, face_fraction=face_fraction, reference=face_v)
    tris = model.face_triangles()
    mesh = Mesh(vertices=img_v, triangles=tris, normals=vertex_normals(img_v, tris))
    coarse = surface_from_mesh(mesh, (size, size))
    lm68 = img_v[model.landmarks68]
    masks = masks_from_ibug68(lm68, coarse.mask, brow_px=0.6 * scale)
    surface = PixelSurface(depth=coarse.depth, normals=coarse.normals, mask=masks.face)
    mm = scale / 10.0  # ICT units are centimetres
    furrows = tuple(face_furrows(lm68, px_per_mm=mm))
    albedo = skin_albedo(size, size, rng)
    p0, q0 = gradients_from_normals(np.where(coarse.mask[..., None], coarse.normals, (0.0, 0.0, -1.0)))
    image, dz, labels = render_detail_scene(p0, q0, coarse.mask, furrows, albedo, coefficients, rng)
    dz = np.where(masks.face, dz, 0.0)
    labels = np.where(masks.face, labels, -1)
    return DetailScene(image=image, surface=surface, masks=masks, coefficients=np.asarray(coefficients, float),
                       albedo=albedo, dz=dz, labels=labels, furrows=furrows, px_per_mm=mm, mesh=mesh)
