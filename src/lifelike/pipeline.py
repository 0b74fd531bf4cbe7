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
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from lifelike.errors import UsageError
from lifelike.face.coarse import coarse_mesh, face_surfaces, grid_mesh, surface_from_mesh
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.io.images import DEFAULT_BOMB_PIXELS, DEFAULT_MAX_PIXELS, load_photo
from lifelike.lighting import fit_lighting
from lifelike.types import FaceMasks, Landmarks, Lighting, Mesh, Photo, PixelSurface, Strands
from lifelike.worker import WarningCollector, Worker

if TYPE_CHECKING:  # the later stages are imported where they run (a --no-hair run never loads hair)
    from lifelike.detail import DetailOptions
    from lifelike.detail.recover import DetailResult
    from lifelike.hair.pipeline import HairOptions, HairResult
    from lifelike.head.output import Head
    from lifelike.rig.transfer import Rig

__all__ = ["ReconstructOptions", "Character", "reconstruct", "head_pose", "STAGES", "PRESETS", "preset_options"]

logger = logging.getLogger(__name__)

#: Stage names in order, as they appear in ``result.json``'s ``seconds`` and the progress bar.
STAGES = ("load", "landmarks", "dense_mesh", "lighting", "hair_maps", "detail", "mesh", "hair", "rig", "head")
#: ``--preset`` names, fastest first.
PRESETS = ("fast", "balanced", "best")
EXPRESSION_SETS = ("all", "arkit", "thesis7")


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
    wrinkles : bool
        Run the detail stage (chapter 2).
    detail_method : {"residual", "thesis"}
        ``residual`` (default, measured best) or the thesis's per-wrinkle model.
    hair : bool
        Run the hair stage (chapter 3).
    expressions : {"all", "arkit", "thesis7"} or None
        Which blendshapes the rig gets (the template's 52 ARKit units, the thesis's 7, or both);
        None skips the rig.
    template : str or None
        A user template (GLB with morph targets); None = the default MakeHuman head from anny.
    stage_timeout : float or None
        Seconds any one stage may run before it stops with ``LimitExceededError``. None (the
        default of the Python API): no limit and no ``SIGALRM`` handler is armed; the CLI asks for 900.
    memory_limit_mb : float or None
        Resident memory the process may reach during a stage (None: no limit).
    head : bool
        Wrap the whole MakeHuman head (standard topology and UVs, eyes, teeth, tongue) onto the
        face: the character's files are then the head, the pixel-aligned face goes to
        ``face.glb`` (on by default and in ``best``; off in ``fast`` and with
        ``--output-face-only``).
    dense_morphs : bool
        Write every morph target densely (one delta per vertex) in character.glb/.usdz and
        head.glb/.usda, for importers that do not read glTF sparse accessors (or USD
        ``pointIndices``); default False: sparse wherever that is smaller.
    preset : {"fast", "balanced", "best"}
        Only recorded here; :func:`preset_options` turns a preset into options.
    detail_options, hair_options :
        The stages' own hyper-parameters (:class:`lifelike.detail.DetailOptions`,
        :class:`lifelike.hair.HairOptions`); None = their defaults.
    """

    face: int = 0
    stride: int | None = None
    vertex_budget: int = 150_000
    subdivisions: int = 2
    max_pixels: int = DEFAULT_MAX_PIXELS
    bomb_pixels: int = DEFAULT_BOMB_PIXELS
    seed: int = 0
    wrinkles: bool = True
    detail_method: str = "residual"
    hair: bool = True
    expressions: str | None = "all"
    template: str | None = None
    stage_timeout: float | None = None
    memory_limit_mb: float | None = None
    head: bool = True
    dense_morphs: bool = False
    preset: str = "balanced"
    detail_options: DetailOptions | None = None
    hair_options: HairOptions | None = None

    def __post_init__(self):
        if self.expressions is not None and self.expressions not in EXPRESSION_SETS:
            raise UsageError(f"expressions must be one of {', '.join(EXPRESSION_SETS)}, got {self.expressions!r}",
                             parameters=("expressions",))
        if self.detail_method not in ("residual", "thesis"):
            raise UsageError(f"detail_method must be 'residual' or 'thesis', got {self.detail_method!r}",
                             parameters=("detail_method",))
        if self.preset not in PRESETS:
            raise UsageError(f"preset must be one of {', '.join(PRESETS)}, got {self.preset!r}", parameters=("preset",))
        if self.stride is not None and self.stride < 1:
            raise UsageError(f"stride must be 1 or more, got {self.stride}", parameters=("stride",))
        if self.vertex_budget < 1000:
            raise UsageError(f"vertex_budget must be at least 1000, got {self.vertex_budget}",
                             parameters=("vertex_budget",))
        if self.face < 0:
            raise UsageError(f"face must be 0 or more, got {self.face}", parameters=("face",))


@dataclass(frozen=True)
class Character:
    """Everything :func:`reconstruct` found, stage by stage.

    Attributes
    ----------
    photo : Photo
    landmarks : Landmarks
    masks : FaceMasks
    coarse : Mesh            the 478-landmark mesh (898 triangles).
    surface : PixelSurface   full-resolution depth and normals of the landmark oval (the head wraps onto it).
    mesh : Mesh              the pixel-aligned grid mesh (the character's skin, up to the hairline).
    stride : int             pixels between grid vertices.
    lighting : Lighting
    head_rotation : (3, 3) float64   head frame in image space (columns: right, down, forward).
    seconds : dict[str, float]       wall time per stage.
    warnings : list[str]             what the user should know (downscaled, several faces...).
    coarse_surface : PixelSurface    the face's surface (the oval's and beyond) before the detail stage.
    detail : DetailResult or None    chapter 2's result.
    hair : HairResult or None        chapter 3's result (strands rooted on ``mesh``).
    rig : Rig or None                chapter 4's blendshapes on ``mesh``.
    strand_deltas : (K, P, 3) float32 or None   Eq. (5.1): the rig's blendshapes on the hair.
    options : ReconstructOptions     what produced it.
    head : lifelike.head.output.Head or None   the wrapped standard-topology head.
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
    coarse_surface: PixelSurface | None = None
    detail: DetailResult | None = None
    hair: HairResult | None = None
    rig: Rig | None = None
    strand_deltas: np.ndarray | None = None
    options: ReconstructOptions | None = None
    head: Head | None = None

    @property
    def strands(self) -> Strands | None:
        return None if self.hair is None else self.hair.strands

    def save(self, folder: str | os.PathLike, *, force: bool = False) -> dict:
        """Write every output file into ``folder`` as ``lifelike reconstruct`` does (section 5.6).

        The folder is written atomically (staged, then renamed); it must be empty or absent
        unless ``force``. Returns the content of ``result.json``.
        """
        from lifelike.outputs import write_outputs  # the writers load only when something is saved

        return write_outputs(self, folder, force=force)


Progress = Callable[[str], None]


class _Timer:
    def __init__(self, progress: Progress | None, options: "ReconstructOptions"):
        self.seconds: dict[str, float] = {}
        self._progress = progress
        self._options = options

    @contextmanager
    def stage(self, name: str):
        from lifelike.limits import guarded

        if self._progress is not None:
            self._progress(name)
        start = time.perf_counter()
        try:
            with guarded(name, seconds=self._options.stage_timeout, memory_mb=self._options.memory_limit_mb):
                yield
        finally:
            self.seconds[name] = round(time.perf_counter() - start, 4)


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
    from threadpoolctl import threadpool_limits

    timer = _Timer(progress, options)
    collector = WarningCollector()
    root = logging.getLogger("lifelike")
    root.addHandler(collector)
    # One BLAS thread: the thread count changes the last bits of dense products, and the same
    # photo and seed must give the same bytes whatever the machine or the worker count. The
    # pipeline's heavy parts are sparse solves and image filters, which this does not slow.
    blas = threadpool_limits(limits=1, user_api="blas")
    # One worker thread beside the main one, its jobs run in order: the hair maps beside the
    # dense mesh and the lighting, the head's wrap beside the mesh and hair stages, the head's
    # bake beside the rig. Each job reads only finished results: the bytes of a serial run.
    worker = Worker(collector)
    try:
        photo, video = _load(photo, options, timer)
        landmarks, masks = _landmarks(photo, video, options, timer)
        detection_job = None
        if options.hair or options.wrinkles:
            _import_stages({"lifelike.hair.pipeline": True})
            detection_job = worker.submit(_hair_detection, photo, landmarks, masks, options)
        coarse, surface, face = _dense_mesh(photo, video, landmarks, masks, options, timer)
        with timer.stage("lighting"):
            lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
        _import_stages({"sklearn.cluster": options.hair, "lifelike.detail": options.wrinkles,  # beside the hair maps
                        "lifelike.rig.transfer": options.expressions is not None, "lifelike.head.output": options.head})
        detection, detail, surface, skin = _hair_maps_and_detail(
            photo, masks, surface, face, lighting, worker, detection_job, options, timer)
        wrap_job = worker.submit(_wrap_head, surface, landmarks) if options.head else None
        with timer.stage("mesh"):
            stride = choose_stride(int(skin.mask.sum()), options)
            mesh = grid_mesh(skin, stride=stride)
        hair = None
        if options.hair:
            with timer.stage("hair"):
                hair = _hair(photo, landmarks, masks, surface, mesh, detail, detection, options)
        character = Character(
            photo=photo, landmarks=landmarks, masks=masks, coarse=coarse, surface=surface, mesh=mesh,
            stride=stride, lighting=lighting, head_rotation=head_pose(landmarks), seconds=timer.seconds,
            warnings=collector.messages, coarse_surface=face, detail=detail, hair=hair, options=options,
        )
        bake_job = None if wrap_job is None else worker.submit(
            _bake_head, character, wrap_job, map_size=_head_map_size(options))
        rig, strand_deltas = _rig_and_strand_deltas(mesh, landmarks, hair, options, timer)
        character = replace(character, rig=rig, strand_deltas=strand_deltas)
        if bake_job is not None:
            from lifelike.head.output import finish_head

            with timer.stage("head"):
                character = replace(character, head=finish_head(worker.take(bake_job).value, character))
            # the head's own seconds (on the worker thread), not the wait for it
            timer.seconds["head"] = round(sum(character.head.seconds.values()), 4)
        if video is not None:
            character.warnings.append(
                f"video: reference frame {video.reference_index}; {len(video.rejected)} overreacted and "
                f"{len(video.lost)} untracked frames left out")
    finally:
        worker.close()
        blas.unregister()
        root.removeHandler(collector)
    return character


def _import_stages(wanted: dict[str, bool]) -> None:
    """Import on the main thread what the worker's jobs need, so that the worker imports nothing:
    two threads importing at once can meet in a package's circular imports (``_DeadlockError`` or a
    partially initialised module, CPython gh-83065; SciPy and scikit-learn have such cycles).
    ``wanted``: module -> whether this run needs it (``sklearn.cluster``: the hair stage's k-means)."""
    import importlib

    for name, needed in wanted.items():
        if needed:
            importlib.import_module(name)


def _wrap_head(surface, landmarks):
    from lifelike.head.output import head_template, wrap_head

    return wrap_head(head_template(), surface, landmarks)


def _bake_head(character, wrap_job, *, map_size: int):
    from lifelike.head.output import bake_head

    wrapped = wrap_job.result()  # ready: it ran before on the same worker
    baked = bake_head(character, map_size=map_size, wrap=wrapped.value)
    baked.seconds["wrap"] = wrapped.seconds
    return baked


def _load(photo, options: ReconstructOptions, timer: _Timer):
    """The ``load`` stage: ``(Photo, VideoReconstruction or None)``."""
    video = None
    with timer.stage("load"):
        if not isinstance(photo, Photo) and is_video(photo):
            # Section 4.4: the rest shape by structure from motion; the image stages run on
            # the reference (most neutral) frame.
            from lifelike.video import rest_shape_from_video

            video = rest_shape_from_video(photo)
            photo = video.photo
        elif not isinstance(photo, Photo):
            photo = load_photo(photo, max_pixels=options.max_pixels, bomb_pixels=options.bomb_pixels)
    return photo, video


def _landmarks(photo: Photo, video, options: ReconstructOptions, timer: _Timer):
    """The ``landmarks`` stage: ``(landmarks, masks)``; a video's landmarks stand in for the photo's."""
    with timer.stage("landmarks"):
        landmarks = video.landmarks if video is not None else detect_landmarks(photo, face=options.face)
        masks = face_masks(landmarks, (photo.height, photo.width))
    return landmarks, masks


def _dense_mesh(photo: Photo, video, landmarks, masks, options: ReconstructOptions, timer: _Timer):
    """The ``dense_mesh`` stage: ``(coarse mesh, oval's surface, face's to the hairline)``; or a video's rest shape."""
    shape = (photo.height, photo.width)
    with timer.stage("dense_mesh"):
        coarse = coarse_mesh(landmarks)
        if video is not None:
            surface = face = surface_from_mesh(video.mesh, shape, region=masks.face)
        else:
            surface, face = face_surfaces(photo.pixels, landmarks, masks, subdivisions=options.subdivisions)
    return coarse, surface, face


def _hair_maps_and_detail(photo, masks, surface, face, lighting, worker, detection_job, options, timer: _Timer):
    """The ``hair_maps`` (their job on the worker, None: no hair nor wrinkles) and ``detail`` stages: ``(Detection
    or None, DetailResult or None, detailed oval (the head's), detailed face)`` (as they were without detail)."""
    hair_mask = detection = None
    if detection_job is not None:
        with timer.stage("hair_maps"):
            # H before both stages (5.3): the detail stage must not read beard as wrinkles;
            # the hair stage reuses this detection (the Gabor bank is its costliest step).
            done = worker.take(detection_job)
            detection = done.value
            hair_mask = detection.hair_mask((photo.height, photo.width))
        timer.seconds["hair_maps"] = done.seconds  # its own time on the worker, not the wait for it
    detail = None
    if options.wrinkles:
        with timer.stage("detail"):
            glasses = None if detection is None else detection.zones.glasses
            oval, detail = _detail(photo, surface, face, lighting, masks, hair_mask, glasses, options)
            surface = PixelSurface(depth=oval.depth, normals=oval.normals, mask=surface.mask)
            face = PixelSurface(depth=detail.depth, normals=detail.normals, mask=face.mask)
    return detection, detail, surface, face


def _rig_and_strand_deltas(mesh, landmarks, hair, options: ReconstructOptions, timer: _Timer):
    """The ``rig`` stage: the rig on ``mesh`` and its blendshapes on the hair, Eq. (5.1) (None, None
    without expressions)."""
    if options.expressions is None:
        return None, None
    strand_deltas = None
    with timer.stage("rig"):
        rig = _rig(mesh, landmarks, options)
        if hair is not None and hair.strands.n_strands:
            from lifelike.rig.hair import strand_morph_targets

            strand_deltas = strand_morph_targets(mesh, hair.strands, rig.deltas).astype(np.float32)
    return rig, strand_deltas


def _head_map_size(options: ReconstructOptions) -> int:
    # MakeHuman's UV layout gives the face a small part of the atlas: 2048 keeps more of the photo.
    return 2048 if options.preset == "best" else 1024


def _hair_detection(photo, landmarks, masks, options):
    """Orientation maps M, O and the hair map H (Eqs. (3.1)-(3.4)) with the traces."""
    from lifelike.hair.pipeline import HairOptions, detect_hairs

    return detect_hairs(photo.pixels, landmarks, masks, options=options.hair_options or HairOptions())


def _detail(photo, surface, face, lighting, masks, hair_mask, glasses, options):
    from lifelike.detail import DetailOptions, recover_face

    return recover_face(photo.pixels, surface, face, lighting, masks, hair_mask=hair_mask, glasses_mask=glasses,
                        method=options.detail_method, options=options.detail_options or DetailOptions())


def _hair(photo, landmarks, masks, surface, mesh, detail, detection, options):
    from lifelike.hair import HairOptions, grow_hair

    return grow_hair(photo, landmarks, masks, surface, mesh,
                     wrinkle_mask=None if detail is None else detail.wrinkle_mask,
                     options=options.hair_options or HairOptions(), rng=np.random.default_rng(options.seed),
                     detection=detection)


def _rig(mesh, landmarks, options):
    from lifelike.rig.templates import default_template, select_expressions, template_from_glb
    from lifelike.rig.transfer import ExpressionTransfer

    if options.template is None:
        template = default_template(options.expressions)
    else:
        template = select_expressions(template_from_glb(options.template), options.expressions)
    return ExpressionTransfer(template, mesh, landmarks).rig()


def preset_options(preset: str = "balanced", **overrides) -> ReconstructOptions:
    """Options for ``--preset``: ``fast`` (seconds: thesis detail, no hair densification, the 7
    expressions, a smaller mesh, the face without the head), ``balanced`` (the defaults: the
    whole head) or ``best`` (a larger mesh, the head's maps at 2048).
    Explicit ``overrides`` win over the preset."""
    if preset not in PRESETS:
        raise UsageError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}", parameters=("preset",))
    base = {"preset": preset}
    if preset == "fast":
        from lifelike.hair import HairOptions

        base.update(vertex_budget=60_000, detail_method="thesis", expressions="thesis7",
                    hair_options=HairOptions(densify=False), head=False)
    elif preset == "best":
        base.update(vertex_budget=500_000)
    base.update({k: v for k, v in overrides.items() if v is not None})
    return ReconstructOptions(**base)


VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")


def is_video(path) -> bool:
    """Whether ``path`` names a video (by suffix): ``reconstruct`` then runs section 4.4 on it."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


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
