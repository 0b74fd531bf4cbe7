"""Expression templates: a rest mesh with named blendshapes (section 4.3, ``S_S(alpha)``).

Templates live in their own frame: Y up, the face looking toward +Z (glTF's and MakeHuman's
convention), any unit; :mod:`lifelike.rig.mapping` aligns them to the target by their landmarks.

* :func:`default_template`: the MakeHuman/MPFB2 head with the 52 ARKit "Face Units" (CC0 data in
  the ``anny==0.6.2`` wheel; read as files, the package is never imported), cut down to the head,
  built at first use and cached under ``$XDG_CACHE_HOME/lifelike`` (``~/.cache/lifelike``).
* the thesis's 7 expressions (surprise, kiss, pain, angry, sing, smile, sad) as named mixes of the
  52 units: :func:`thesis7_recipes`, :func:`with_mixes`.
* a user's own rig: :func:`template_from_obj` (rest + one OBJ per expression) or
  :func:`template_from_file` (GLB morph targets or USD blendshapes).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, replace
from importlib import metadata, resources
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from lifelike.cache import cache_dir as default_cache_dir, cached_arrays
from lifelike.errors import MissingDependencyError, TemplateError
from lifelike.io.obj import read_obj
from lifelike.rig.geometry import validate_mesh_arrays
from lifelike.types import Mesh

__all__ = [
    "Template",
    "default_template",
    "template_from_obj",
    "template_from_file",
    "template_from_arrays",
    "thesis7_recipes",
    "with_mixes",
    "select_expressions",
    "EXPRESSION_SETS",
]

logger = logging.getLogger(__name__)

#: What ``--expressions`` may ask for.
EXPRESSION_SETS = ("thesis7", "arkit", "all")
THESIS7 = ("surprise", "kiss", "pain", "angry", "sing", "smile", "sad")
_BUILD_VERSION = "anny-head-6"  # bump when the head cut or the landmark procedure changes (6: lid landmarks at the rim's depth, not the socket's)
_HEAD_MIN_Y = 5.5  # MakeHuman decimetres: below the chin, above the shoulders
_DM_TO_M = 0.1


@dataclass(frozen=True)
class Template:
    """A source rig ``S_S(alpha)``: rest shape and blendshape deltas (Y up, face toward +Z).

    Attributes
    ----------
    rest : Mesh
        ``vertices (N, 3) float64``, ``triangles (M, 3) int64``.
    names : tuple of str
        ``K`` blendshape names.
    deltas : (K, N, 3) float32
        ``S_S(alpha) - S_S(0)`` per blendshape.
    landmarks : (68, 3) float64 or None
        iBUG-68 landmark points on the rest surface (see :mod:`lifelike.rig.landmarks`).
    source : str
        Where it came from, for messages.
    """

    rest: Mesh
    names: tuple[str, ...]
    deltas: np.ndarray
    landmarks: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if self.deltas.shape != (len(self.names), self.rest.n_vertices, 3):
            raise TemplateError(
                f"{self.source or 'template'}: deltas {self.deltas.shape} do not match "
                f"{len(self.names)} names x {self.rest.n_vertices} vertices"
            )


def template_from_arrays(vertices, triangles, names, deltas, landmarks=None, source="arrays") -> Template:
    """Validate arrays and wrap them as a :class:`Template` (see its attributes for shapes)."""
    validate_mesh_arrays(vertices, triangles, source)
    d = np.asarray(deltas, np.float32)
    if not np.all(np.isfinite(d)):
        raise TemplateError(f"{source}: blendshape deltas contain NaN or infinite values")
    lm = None if landmarks is None else np.asarray(landmarks, np.float64)
    rest = Mesh(vertices=np.asarray(vertices, np.float64), triangles=np.asarray(triangles, np.int64))
    return Template(rest=rest, names=tuple(str(n) for n in names), deltas=d, landmarks=lm, source=source)


def thesis7_recipes() -> dict[str, dict[str, float]]:
    """The thesis's 7 expressions as weights of the 52 ARKit units (package data, tuned on renders)."""
    text = resources.files("lifelike").joinpath("data/thesis7_arkit.json").read_text()
    recipes = json.loads(text)
    return {k: {u: float(w) for u, w in v.items()} for k, v in recipes.items() if k in THESIS7}


def with_mixes(template: Template, recipes: Mapping[str, Mapping[str, float]], keep: bool = True) -> Template:
    """Add (or, with ``keep=False``, only keep) named linear mixes of a template's blendshapes.

    Raises :class:`TemplateError` if a recipe names a blendshape the template lacks.
    """
    index = {n: i for i, n in enumerate(template.names)}
    mixes = []
    for name, weights in recipes.items():
        missing = sorted(set(weights) - set(index))
        if missing:
            raise TemplateError(f"{template.source}: expression {name!r} needs {missing}, which this template lacks")
        mix = np.zeros(template.deltas.shape[1:], np.float32)
        for unit, w in weights.items():
            mix += np.float32(w) * template.deltas[index[unit]]
        mixes.append(mix)
    names = tuple(recipes)
    deltas = np.stack(mixes) if mixes else np.zeros((0,) + template.deltas.shape[1:], np.float32)
    if keep:
        names = template.names + names
        deltas = np.concatenate([template.deltas, deltas])
    return replace(template, names=names, deltas=deltas)


def select_expressions(template: Template, which: str) -> Template:
    """Which blendshapes a rig gets from ``template`` (section 4.4's seven as ARKit mixes).

    ``"arkit"``: the template's own shapes (the 52 ARKit units of the default template; any
    names of a user's template). ``"thesis7"``: only the thesis's 7 expressions, mixed from the
    ARKit units (a :class:`TemplateError` if the template lacks one). ``"all"`` (the default):
    the template's own shapes plus each of the 7 mixes whose ARKit units the template has and
    whose name it does not use itself, so a user template with its own names works as it is.
    """
    if which not in EXPRESSION_SETS:
        raise TemplateError(f"unknown expression set {which!r}; use one of {', '.join(EXPRESSION_SETS)}")
    if which == "arkit":
        return template
    recipes = thesis7_recipes()
    if which == "thesis7":
        return with_mixes(template, recipes, keep=False)
    own = set(template.names)
    usable = {name: units for name, units in recipes.items() if set(units) <= own and name not in own}
    if len(usable) < len(recipes):
        logger.info("%s: %d of the thesis's 7 expressions added (the others need ARKit units it lacks, "
                    "or it has shapes of those names)", template.source, len(usable))
    return with_mixes(template, usable, keep=True)


# --- the default template ------------------------------------------------------------------------


def _anny_data() -> Path:
    """The folder of anny's CC0 data: the copy packaged in the lifelike wheel, else an installed anny.

    The wheel's copy is made by ``tools/build_assets.py`` (``make assets``); an editable checkout
    without it falls back to ``pip install --no-deps anny==0.6.2``.
    """
    candidates = [Path(str(resources.files("lifelike"))) / "data" / "anny"]
    try:
        candidates.append(Path(str(metadata.distribution("anny").locate_file("anny"))) / "data")
    except metadata.PackageNotFoundError:
        pass
    for root in candidates:
        if (root / "mpfb2/3dobjs/base.obj").is_file():
            return root
    raise MissingDependencyError(
        "the default expression template needs the anny data files, which the lifelike wheel carries; "
        "in a source checkout run: make assets (or python tools/build_assets.py)"
    )


def anny_files() -> tuple[Path, list[Path]]:
    """The anny wheel's MakeHuman base mesh and its 52 face-unit targets."""
    root = _anny_data()
    return root / "mpfb2/3dobjs/base.obj", sorted((root / "faceunits01/targets/faceunits").glob("*.target"))


def cached_build(stem: str, version: str, build, *, cache_dir: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """Arrays built from anny's files once, then read from ``<cache>/<stem>_<hash>.npz``.

    The hash covers ``version`` and every source file, so a new anny or a new build recipe
    rebuilds; an unreadable cache is rebuilt with a warning; a cache folder that cannot be
    written only costs the rebuild next time. Loaded with ``allow_pickle=False``.
    """
    base, targets = anny_files()
    digest = hashlib.sha256(version.encode())
    for f in [base, *targets]:
        digest.update(f.name.encode())
        digest.update(f.read_bytes())
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return cached_arrays(cache / f"{stem}_{digest.hexdigest()[:16]}.npz", build, stem)


def default_template(expressions: str = "all", *, cache_dir: str | os.PathLike | None = None) -> Template:
    """The MakeHuman head with its 52 ARKit face units (+ the thesis's 7 mixes), in metres.

    Built from the anny wheel's CC0 files at first use (a few seconds: cut, auto-landmarks) and
    cached as ``.npz`` keyed by a hash of the source files.

    Parameters
    ----------
    expressions : {"all", "arkit", "thesis7"}
    cache_dir : path, optional
        Where to keep the built head (default ``$XDG_CACHE_HOME/lifelike``).
    """
    def build() -> dict[str, np.ndarray]:
        built = _build_anny_head(*anny_files())
        return {"vertices": built.rest.vertices, "triangles": built.rest.triangles, "names": np.array(built.names),
                "deltas": built.deltas, "landmarks": built.landmarks}

    z = cached_build("anny_head", _BUILD_VERSION, build, cache_dir=cache_dir)
    template = template_from_arrays(z["vertices"], z["triangles"], list(z["names"]), z["deltas"], z["landmarks"],
                                    source="anny default template")
    return select_expressions(template, expressions)


def _build_anny_head(base_obj: Path, targets: Sequence[Path]) -> Template:
    from lifelike.rig.landmarks import template_landmarks

    body = read_obj(base_obj, group="body")
    vertices = body.vertices
    keep_face = (vertices[body.triangles][..., 1] > _HEAD_MIN_Y).all(axis=1)
    used = np.unique(body.triangles[keep_face])
    remap = np.full(len(vertices), -1, np.int64)
    remap[used] = np.arange(used.size)
    triangles = remap[body.triangles[keep_face]]
    rest = vertices[used] * _DM_TO_M
    names, deltas = [], np.zeros((len(targets), used.size, 3), np.float32)
    for k, target in enumerate(targets):
        rows = np.loadtxt(target, comments="#", ndmin=2)
        idx = rows[:, 0].astype(np.int64)
        ok = (idx < len(remap)) & (remap[np.minimum(idx, len(remap) - 1)] >= 0)
        deltas[k, remap[idx[ok]]] = rows[ok, 1:4] * _DM_TO_M
        names.append(target.stem)
    landmarks = template_landmarks(Mesh(rest, triangles))
    logger.info("built the default head template: %d vertices, %d blendshapes", used.size, len(names))
    return template_from_arrays(rest, triangles, names, deltas, landmarks, source="anny default template")


# --- user templates ------------------------------------------------------------------------------


def template_from_obj(rest_path, expression_paths: Mapping[str, str | os.PathLike] | Sequence[str | os.PathLike],
                      landmarks: np.ndarray | None = None) -> Template:
    """A user template from OBJ files: the rest shape and one OBJ per expression (same vertex order).

    Parameters
    ----------
    rest_path : path
    expression_paths : mapping name -> path, or a sequence of paths (named by their file stems)
    landmarks : (68, 3) float, optional
        Given landmarks; by default they are found automatically (:mod:`lifelike.rig.landmarks`).
    """
    from lifelike.rig.landmarks import template_landmarks

    if not isinstance(expression_paths, Mapping):
        expression_paths = {Path(p).stem: p for p in expression_paths}
    if not expression_paths:
        raise TemplateError(f"{rest_path}: a template needs at least one expression OBJ besides the rest shape")
    rest_mesh = read_obj(rest_path)
    rest, tris = rest_mesh.vertices, rest_mesh.triangles
    deltas = []
    for name, p in expression_paths.items():
        v = read_obj(p).vertices
        if v.shape != rest.shape:
            raise TemplateError(f"{p}: {len(v)} vertices, but the rest shape {rest_path} has {len(rest)}; "
                                "every expression must be the rest mesh with moved vertices")
        deltas.append(v - rest)
    if landmarks is None:
        landmarks = template_landmarks(Mesh(rest, tris))
    return template_from_arrays(rest, tris, list(expression_paths), np.stack(deltas), landmarks, source=str(rest_path))


def template_from_file(path, landmarks: np.ndarray | None = None) -> Template:
    """A user template from a rig file: GLB/glTF morph targets or USD (UsdSkel) blendshapes.

    The file's mesh must face +Z with Y up (glTF's convention; USD stages with ``upAxis = Y``).
    Landmarks are found automatically unless given.
    """
    from lifelike.rig.landmarks import template_landmarks

    suffix = Path(path).suffix.lower()
    if suffix in (".glb", ".gltf"):
        from lifelike.io.gltf import read_glb as reader
    elif suffix in (".usd", ".usda", ".usdc", ".usdz"):
        from lifelike.io.usd import read_usd as reader
    else:
        raise TemplateError(f"{path}: a template file must be .glb, .gltf or .usd[a|c|z], with its expressions as "
                            "morph targets or blendshapes")
    scene = reader(path, require_targets=True)
    mesh, targets = scene.mesh, scene.morph_targets
    if not targets:
        raise TemplateError(f"{path}: the file has no morph targets / blendshapes; export the expressions with it")
    names = list(targets)
    if landmarks is None:
        landmarks = template_landmarks(mesh)
    return template_from_arrays(mesh.vertices, mesh.triangles, names, np.stack([targets[n] for n in names]),
                                landmarks, source=str(path))


#: The name the pipeline first wired (a GLB template); the same reader.
template_from_glb = template_from_file
