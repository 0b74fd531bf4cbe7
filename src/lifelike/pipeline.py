"""The whole job: one photo -> a :class:`Character` (thesis Algorithm 1 and chapter 5).

Stages, each in its own package and run in this order (section 5.2-5.5, Algorithm 4):

1. photo (:mod:`lifelike.io.images`)
2. face: landmarks, region masks, coarse mesh, pixel-aligned surface (:mod:`lifelike.face`)
3. lighting and albedo, Eq. (2.1) (:mod:`lifelike.lighting`)
4. detail: wrinkles into the geometry, chapter 2 (:mod:`lifelike.detail`)
5. hair: strands on the detailed surface, chapter 3 (:mod:`lifelike.hair`)
6. rig: blendshapes on the detailed mesh, chapter 4 (:mod:`lifelike.rig`)

:func:`reconstruct` runs them and times each; :mod:`lifelike.outputs` writes the files.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from lifelike.errors import UsageError
from lifelike.face.coarse import coarse_mesh, grid_mesh, pixel_surface
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.io.images import DEFAULT_BOMB_PIXELS, DEFAULT_MAX_PIXELS, load_photo
from lifelike.lighting import fit_lighting
from lifelike.types import FaceMasks, Landmarks, Lighting, Mesh, Photo, PixelSurface

__all__ = ["ReconstructOptions", "Character", "reconstruct", "head_pose", "STAGES"]

logger = logging.getLogger(__name__)

#: Stage names in order, as they appear in ``result.json``'s ``seconds`` and the progress bar.
STAGES = ("load", "landmarks", "dense_mesh", "lighting")


@dataclass(frozen=True)
class ReconstructOptions:
    """Every option of :func:`reconstruct`, with the defaults that just work.

    Attributes
    ----------
    face : int
        Which face when the photo has several (0 = largest).
    stride : int or None
        Pixels between grid-mesh vertices; ``None`` (default) = 1 unless that exceeds
        ``vertex_budget``, then the smallest stride that fits. Full-resolution detail lives in
        the maps either way.
    vertex_budget : int
        Most vertices the character mesh may have, whatever the photo's size.
    subdivisions : int
        Loop subdivision levels of the coarse mesh before rasterising (smooth shading).
    max_pixels : int
        Photos above this are downscaled (with a warning).
    bomb_pixels : int
        Headers declaring more pixels are refused before decoding.
    seed : int
        Seed of every random choice (hair variations...): same photo + seed = same output.
    """

    face: int = 0
    stride: int | None = None
    vertex_budget: int = 300_000
    subdivisions: int = 2
    max_pixels: int = DEFAULT_MAX_PIXELS
    bomb_pixels: int = DEFAULT_BOMB_PIXELS
    seed: int = 0

    def __post_init__(self):
        if self.stride is not None and self.stride < 1:
            raise UsageError(f"--stride must be 1 or more, got {self.stride}")
        if self.vertex_budget < 1000:
            raise UsageError(f"the vertex budget must be at least 1000, got {self.vertex_budget}")
        if self.face < 0:
            raise UsageError(f"--face must be 0 or more, got {self.face}")


@dataclass(frozen=True)
class Character:
    """Everything :func:`reconstruct` found, stage by stage.

    Attributes
    ----------
    photo : Photo
    landmarks : Landmarks
    masks : FaceMasks
    coarse : Mesh            the 478-landmark mesh (898 triangles).
    surface : PixelSurface   full-resolution depth and normals.
    mesh : Mesh              the pixel-aligned grid mesh (the character's skin).
    stride : int             pixels between grid vertices.
    lighting : Lighting
    head_rotation : (3, 3) float64   head frame in image space (columns: right, down, forward).
    seconds : dict[str, float]       wall time per stage.
    warnings : list[str]             what the user should know (downscaled, several faces...).
    """

    photo: Photo
    landmarks: Landmarks
    masks: FaceMasks
    coarse: Mesh
    surface: PixelSurface
    mesh: Mesh
    stride: int
    lighting: Lighting
    head_rotation: np.ndarray
    seconds: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


Progress = Callable[[str], None]


class _Timer:
    def __init__(self, progress: Progress | None):
        self.seconds: dict[str, float] = {}
        self._progress = progress

    @contextmanager
    def stage(self, name: str):
        if self._progress is not None:
            self._progress(name)
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = round(time.perf_counter() - start, 4)


class _WarningCollector(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def reconstruct(photo: str | Path | Photo, options: ReconstructOptions = ReconstructOptions(), *,
                progress: Progress | None = None) -> Character:
    """Run the pipeline on one photo.

    Parameters
    ----------
    photo : path-like or Photo
    options : ReconstructOptions
    progress : callable, optional
        Called with each stage's name as it starts (the CLI's progress display).

    Returns
    -------
    Character

    Raises
    ------
    LifelikeError
        Any user-caused failure (bad file, no face, ...), with a message saying what to do.
    """
    timer = _Timer(progress)
    collector = _WarningCollector()
    root = logging.getLogger("lifelike")
    root.addHandler(collector)
    try:
        with timer.stage("load"):
            if not isinstance(photo, Photo):
                photo = load_photo(photo, max_pixels=options.max_pixels, bomb_pixels=options.bomb_pixels)
        shape = (photo.height, photo.width)
        with timer.stage("landmarks"):
            landmarks = detect_landmarks(photo, face=options.face)
            masks = face_masks(landmarks, shape)
        with timer.stage("dense_mesh"):
            coarse = coarse_mesh(landmarks)
            surface = pixel_surface(landmarks, masks, shape, subdivisions=options.subdivisions)
            stride = choose_stride(int(surface.mask.sum()), options)
            mesh = grid_mesh(surface, stride=stride)
        with timer.stage("lighting"):
            lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
    finally:
        root.removeHandler(collector)
    return Character(
        photo=photo, landmarks=landmarks, masks=masks, coarse=coarse, surface=surface, mesh=mesh,
        stride=stride, lighting=lighting, head_rotation=head_pose(landmarks), seconds=timer.seconds,
        warnings=collector.messages,
    )


def choose_stride(mask_pixels: int, options: ReconstructOptions) -> int:
    """The requested stride, or the smallest that keeps the grid within the vertex budget."""
    if options.stride is not None:
        return options.stride
    return max(1, math.ceil(math.sqrt(mask_pixels / options.vertex_budget)))


def head_pose(landmarks: Landmarks) -> np.ndarray:
    """Head rotation in image space from the landmarks (columns: right, down, forward).

    Right = the subject's right-to-left eye-corner axis; down = forehead-to-chin, made
    orthogonal to it; forward = right x down (into the photo for a frontal face). For a frontal
    face this is the identity.
    """
    p = landmarks.points
    right = p[263] - p[33]  # subject's right outer eye corner -> left outer eye corner (image +x)
    right /= np.linalg.norm(right)
    down = p[152] - p[10]  # forehead top -> chin
    down -= right * (down @ right)
    down /= np.linalg.norm(down)
    forward = np.cross(right, down)
    return np.column_stack([right, down, forward])


def euler_degrees(rotation: np.ndarray) -> dict[str, float]:
    """Yaw (about the down axis), pitch (about right) and roll (about forward), in degrees."""
    r = rotation
    yaw = math.degrees(math.atan2(-r[2, 0], r[2, 2]))
    pitch = math.degrees(math.asin(float(np.clip(r[2, 1], -1, 1))))
    roll = math.degrees(math.atan2(r[1, 0], r[0, 0]))
    return {"yaw": round(yaw, 3), "pitch": round(pitch, 3), "roll": round(roll, 3)}
