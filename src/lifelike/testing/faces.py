"""Synthetic scenes with known answers, for tests and benchmarks.

The MIT ICT-FaceKit model (read from a path the caller gives: ``../shared/data`` in this
repository's tests; it is never shipped) provides faces whose geometry is exact ground truth.
This module samples identities, places a face in a photo's image space, paints a textured skin
albedo (pores, freckles, moles: texture that must *not* turn into geometry) and renders it under
SH light with the project's own rasteriser.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lifelike.render.raster import interpolate, rasterize, vertex_normals
from lifelike.render.sh import shade
from lifelike.types import Mesh

__all__ = ["IctModel", "load_ict", "sample_identity", "to_image_space", "skin_albedo", "SyntheticRender", "render_face"]


@dataclass(frozen=True)
class IctModel:
    """ICT-FaceKit light model (units: cm, y up, face toward +z).

    Attributes
    ----------
    neutral : (n, 3) float64
    triangles : (m, 3) int64
    identity_deltas : (100, n, 3) float32   PCA modes scaled by their standard deviation.
    expression_names : (57,) str
    expression_deltas : (57, n, 3) float32  identity-independent.
    landmarks68 : (68,) int64               iBUG-68 vertex indices.
    face_vertices : int                     vertices [0, face_vertices) are the face area.
    """

    neutral: np.ndarray
    triangles: np.ndarray
    identity_deltas: np.ndarray
    expression_names: np.ndarray
    expression_deltas: np.ndarray
    landmarks68: np.ndarray
    face_vertices: int

    def face_triangles(self) -> np.ndarray:
        """Triangles whose three vertices are all in the face area."""
        return self.triangles[(self.triangles < self.face_vertices).all(axis=1)]


def load_ict(path: str | Path) -> IctModel:
    """Load ``ict_facekit_light.npz`` (no pickles)."""
    with np.load(path, allow_pickle=False) as data:
        return IctModel(
            neutral=data["neutral"].astype(np.float64),
            triangles=data["triangles"].astype(np.int64),
            identity_deltas=data["identity_deltas"],
            expression_names=data["expression_names"],
            expression_deltas=data["expression_deltas"],
            landmarks68=data["landmarks68"].astype(np.int64),
            face_vertices=int(data["face_vertex_range"][1]),
        )


def sample_identity(model: IctModel, rng: np.random.Generator, *, sigma: float = 1.0, clip: float = 3.0) -> np.ndarray:
    """A random face: neutral + sum_k c_k identity_k with c ~ N(0, sigma^2) clipped to +-clip.

    Returns
    -------
    (n, 3) float64, model units.
    """
    coefficients = np.clip(rng.normal(0.0, sigma, len(model.identity_deltas)), -clip, clip)
    return model.neutral + np.tensordot(coefficients, model.identity_deltas, axes=1).astype(np.float64)


def to_image_space(vertices: np.ndarray, width: int, height: int, *, face_fraction: float = 0.55,
                   rotation: np.ndarray | None = None, reference: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Place model-space vertices (y up, z toward the viewer) in a photo's image space.

    The face (``reference`` points, default all) is centred and scaled so its width is
    ``face_fraction`` of the image width; y and z flip (image space: y down, z away).

    Returns
    -------
    (n, 3) float64 image-space vertices, and the scale (pixels per model unit).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if rotation is not None:
        v = v @ np.asarray(rotation).T
    ref = v if reference is None else v[reference]
    centre = (ref.max(axis=0) + ref.min(axis=0)) / 2
    scale = face_fraction * width / max(np.ptp(ref[:, 0]), 1e-9)
    out = np.empty_like(v)
    out[:, 0] = (v[:, 0] - centre[0]) * scale + (width - 1) / 2
    out[:, 1] = -(v[:, 1] - centre[1]) * scale + (height - 1) / 2
    out[:, 2] = -(v[:, 2] - centre[2]) * scale
    return out, float(scale)


def skin_albedo(height: int, width: int, rng: np.random.Generator, *, base=(0.78, 0.56, 0.46),
                pores: float = 0.04, freckles: int = 120, moles: int = 6) -> np.ndarray:
    """A textured skin albedo image (h, w, 3) float32: smooth blotches, pores, freckles, moles.

    The texture is what a real photo's albedo has and what must not be mistaken for geometry.
    """
    scale = max(height, width) / 1000.0
    albedo = np.ones((height, width, 3), np.float32) * np.asarray(base, np.float32)
    blotch = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0), 40 * scale)
    albedo *= (1 + 0.08 * blotch / (blotch.std() + 1e-9))[:, :, None]
    pore = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0), 0.8 * scale)
    albedo *= (1 + pores * pore / (pore.std() + 1e-9))[:, :, None]
    spots = np.zeros((height, width), np.float32)
    for count, radius, strength in ((freckles, 2.5, 0.25), (moles, 6.0, 0.6)):
        xs = rng.integers(0, width, count)
        ys = rng.integers(0, height, count)
        for x, y in zip(xs, ys):
            cv2.circle(spots, (int(x), int(y)), max(1, int(radius * scale)), strength, -1, lineType=cv2.LINE_AA)
    spots = cv2.GaussianBlur(spots, (0, 0), 1.0 * scale)
    albedo *= (1 - np.clip(spots, 0, 0.8))[:, :, None] * np.array([1.0, 0.92, 0.88], np.float32) + (spots[:, :, None] > 0) * 0
    return np.clip(albedo, 0, 1)


@dataclass(frozen=True)
class SyntheticRender:
    """A rendered scene and its ground truth.

    Attributes
    ----------
    image : (h, w, 3) float32       the 'photo' (background grey).
    depth : (h, w) float64          true image-space depth (+inf off the mesh).
    normals : (h, w, 3) float64     true normals (0 off the mesh).
    mask : (h, w) bool              pixels covered by the mesh.
    albedo : (h, w, 3) float32      true albedo.
    coefficients : (3, 9) float64   true SH light.
    mesh : Mesh                     the image-space mesh rendered.
    """

    image: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    albedo: np.ndarray
    coefficients: np.ndarray
    mesh: Mesh


def render_face(mesh: Mesh, width: int, height: int, coefficients: np.ndarray, albedo: np.ndarray,
                *, background: float = 0.35) -> SyntheticRender:
    """Render an image-space mesh with Lambertian SH shading (Eq. (2.1)) and a per-pixel albedo."""
    fragments = rasterize(mesh.vertices, mesh.triangles, width, height)
    normals = interpolate(fragments, vertex_normals(mesh.vertices, mesh.triangles) if mesh.normals is None else mesh.normals)
    length = np.linalg.norm(normals, axis=2, keepdims=True)
    normals = np.where(length > 0, normals / np.maximum(length, 1e-12), 0.0)
    mask = fragments.mask
    image = np.full((height, width, 3), background, np.float32)
    image[mask] = np.clip(shade(normals[mask], coefficients, albedo[mask]), 0, 1)
    return SyntheticRender(image=image, depth=fragments.depth, normals=normals, mask=mask, albedo=albedo,
                           coefficients=np.asarray(coefficients, np.float64), mesh=mesh)


def similarity_align(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Map ``source`` points onto corresponding ``target`` points by the least-squares similarity
    (Umeyama 1991: rotation, uniform scale, translation); returns the moved ``source`` (n, 3)."""
    source, target = np.asarray(source, np.float64), np.asarray(target, np.float64)
    ms, mt = source.mean(axis=0), target.mean(axis=0)
    x, y = source - ms, target - mt
    u, s, vt = np.linalg.svd(y.T @ x)
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(u @ vt))
    rotation = u @ d @ vt
    scale = np.trace(np.diag(s) @ d) / max((x ** 2).sum(), 1e-300)
    return scale * x @ rotation.T + mt


def depth_error_on_ict(model: IctModel, rng: np.random.Generator, *, size: int = 640, sigma: float = 1.0) -> float:
    """Reconstruct one random ICT face from its render; mean 3D error after a similarity
    alignment, as a fraction of the face size (diagonal of the 3D landmarks' bounding box)."""
    from lifelike.face.coarse import pixel_surface
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.io.images import photo_from_array
    from lifelike.render.sh import directional_light

    vertices, _ = to_image_space(sample_identity(model, rng, sigma=sigma), size, size,
                                 reference=np.arange(model.face_vertices))
    render = render_face(Mesh(vertices, model.triangles), size, size,
                         directional_light(rng.normal([0, 0, -1], 0.3), ambient=0.35), skin_albedo(size, size, rng))
    landmarks = detect_landmarks(photo_from_array(render.image))
    surface = pixel_surface(landmarks, face_masks(landmarks, (size, size)), (size, size))
    m = surface.mask & render.mask
    rows, cols = np.nonzero(m)
    ours = np.column_stack([cols, rows, surface.depth[m]])
    truth = np.column_stack([cols, rows, render.depth[m]])
    face_size = np.linalg.norm(np.ptp(vertices[model.landmarks68], axis=0))
    return float(np.linalg.norm(similarity_align(ours, truth) - truth, axis=1).mean() / face_size)
