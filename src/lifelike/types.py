"""Shared result types that flow between the pipeline stages.

Coordinate conventions (used everywhere inside the library):

* **Image space**: ``x`` = column, ``y`` = row, in pixels of the *full-resolution* photo, with pixel
  centres at integer coordinates (pixel ``(0, 0)`` covers ``[-0.5, 0.5]^2``); ``z`` = depth in the
  same pixel units, pointing *away* from the camera (OpenCV camera frame: right-handed, x right,
  y down, z forward). Smaller ``z`` is closer to the camera. The camera is orthographic along z.
* **Export space** (GLB/OBJ/USD files): metres, Y up, right-handed, the face looking toward +Z:
  ``X = s x, Y = -s y, Z = -s z`` (a rotation by 180 degrees about X, so handedness is kept), with
  ``s`` chosen so the interocular distance is 63 mm. See :mod:`lifelike.io.units`.

All arrays are numpy arrays; shapes and dtypes are given as ``(n, 3) float64``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Photo", "Mesh", "Landmarks", "Lighting", "Strands", "FaceMasks", "PixelSurface"]


@dataclass(frozen=True)
class Photo:
    """A decoded photo.

    Attributes
    ----------
    pixels : (h, w, 3) float32
        Linear-ish sRGB values in [0, 1] (no gamma removal: the thesis works on image values).
    path : str or None
        Where it came from, for messages and reports.
    original_size : (int, int)
        ``(width, height)`` of the file before any downscaling by the pixel limit.
    scale : float
        ``pixels`` size / original size (1.0 unless the pixel limit downscaled it).
    """

    pixels: np.ndarray
    path: str | None = None
    original_size: tuple[int, int] = (0, 0)
    scale: float = 1.0

    @property
    def width(self) -> int:
        return int(self.pixels.shape[1])

    @property
    def height(self) -> int:
        return int(self.pixels.shape[0])


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in image space (see the module docstring).

    Attributes
    ----------
    vertices : (n, 3) float64
    triangles : (m, 3) int64
        Wound so that ``cross(v1 - v0, v2 - v0)`` points toward the camera (negative z) for a
        front-facing triangle: counter-clockwise as the photo is displayed (y down), i.e. a
        negative signed area in (x, y). The export transform (a proper rotation) keeps glTF's
        counter-clockwise front faces.
    normals : (n, 3) float64 or None
        Unit per-vertex normals.
    uv : (n, 2) float64 or None
        Texture coordinates in [0, 1], v up (glTF flips it on export).
    pixel : (n, 2) int64 or None
        For pixel-aligned meshes: the ``(col, row)`` of the photo pixel each vertex sits on.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    uv: np.ndarray | None = None
    pixel: np.ndarray | None = None

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])


@dataclass(frozen=True)
class Landmarks:
    """Face landmarks of one face in one photo.

    Attributes
    ----------
    points : (478, 3) float64
        MediaPipe face-mesh landmarks (468 + 10 iris) in image space.
    box : (4,) float64
        ``x0, y0, x1, y1`` pixel box of the 2D landmarks.
    confidence : float
        Detector score of this face in [0, 1].
    face_index : int
        Which face of the photo (0 = largest).
    n_faces : int
        How many faces were found.
    """

    points: np.ndarray
    box: np.ndarray
    confidence: float
    face_index: int = 0
    n_faces: int = 1

    @property
    def face_size(self) -> float:
        """Diagonal of the bounding box of the 3D landmarks (the project's 'face size')."""
        span = self.points.max(axis=0) - self.points.min(axis=0)
        return float(np.linalg.norm(span))


@dataclass(frozen=True)
class Lighting:
    """Second-order spherical-harmonics lighting and albedo, Eq. (2.1).

    ``I_i = rho_i * (l . Y(n_i))`` per colour channel.

    Attributes
    ----------
    coefficients : (3, 9) float64
        SH coefficients ``l`` per RGB channel, in the basis of :func:`lifelike.render.sh.sh_basis`.
    albedo : (h, w, 3) float32
        De-lit per-pixel albedo ``rho`` over the face mask (skin mean elsewhere).
    skin_albedo : (3,) float64
        Mean skin albedo (the initial albedo of Eq. (2.1)).
    residual_rms : float
        RMS of ``I - rho (l . Y)`` over the fitted pixels, image units.
    iterations : int
        Alternations of l and rho until the stopping rule held.
    """

    coefficients: np.ndarray
    albedo: np.ndarray
    skin_albedo: np.ndarray
    residual_rms: float = float("nan")
    iterations: int = 0


@dataclass(frozen=True)
class Strands:
    """Hair strands in USD ``BasisCurves`` layout (linear curves).

    Attributes
    ----------
    points : (P, 3) float64
        All strand points, strand after strand, root first, image space.
    counts : (S,) int64
        Points per strand; ``counts.sum() == P``.
    widths : (P,) float64
        Width at each point, tapering to 0 at the tip (pixel units).
    region : (S,) int64
        Region label per strand (see :data:`lifelike.hair.REGIONS`).
    root_triangle : (S,) int64
        Mesh triangle each root sits on (-1 if not attached).
    root_barycentric : (S, 3) float64
        Barycentric coordinates of each root on its triangle (Eq. (5.1) carries them).
    colors : (S, 3) float64
        Linear RGB colour of each strand, sampled from the photo (empty: not known).
    """

    points: np.ndarray
    counts: np.ndarray
    widths: np.ndarray
    region: np.ndarray
    root_triangle: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    root_barycentric: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def n_strands(self) -> int:
        return int(self.counts.shape[0])


@dataclass(frozen=True)
class FaceMasks:
    """Per-pixel region masks of one face, from its landmarks (all ``(h, w) bool``).

    Attributes
    ----------
    face : the face region the detail stages work on: the landmark face oval minus ``eyes`` and
        ``mouth`` (the pixel-aligned mesh covers exactly this).
    eyes : inside the eyelid contours (both eyes).
    mouth : inside the inner lip contour.
    brows : a band around each eyebrow.
    lips : between the outer and inner lip contours.
    """

    face: np.ndarray
    eyes: np.ndarray
    mouth: np.ndarray
    brows: np.ndarray
    lips: np.ndarray


@dataclass(frozen=True)
class PixelSurface:
    """The pixel-aligned dense face (section 2.3: "a direct vertex-pixel relation").

    The smooth coarse surface rasterised at the photo's full resolution: one depth and one normal
    per pixel. :func:`lifelike.face.coarse.grid_mesh` turns it into a triangulated grid with one
    vertex per pixel (or per ``stride`` pixels).

    Attributes
    ----------
    depth : (h, w) float64
        Image-space z of the surface at each pixel centre; NaN where the surface does not cover.
    normals : (h, w, 3) float64
        Unit normals (pointing toward the camera, negative z); 0 where not covered.
    mask : (h, w) bool
        The face region (``FaceMasks.face``) intersected with the surface's coverage.
    """

    depth: np.ndarray
    normals: np.ndarray
    mask: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.depth.shape[0]), int(self.depth.shape[1]))
