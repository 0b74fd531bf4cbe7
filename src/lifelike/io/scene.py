"""The format-neutral data of :mod:`lifelike.io`: what the writers take and the readers return.

:class:`CharacterExport` is the one export model: :func:`lifelike.io.gltf.write_glb`,
:func:`lifelike.io.gltf.glb_bytes` and :func:`lifelike.io.usd.write_usd` all take it, each writing
the part its format can hold. :class:`Scene` is what :func:`lifelike.io.gltf.read_glb` and
:func:`lifelike.io.usd.read_usd` return.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

import numpy as np

from lifelike.types import Mesh, Strands

if TYPE_CHECKING:  # annotations only: the rig stage comes after io (and imports it)
    from lifelike.io.gltf import GltfTexture
    from lifelike.io.units import ExportTransform
    from lifelike.rig.transfer import Rig

__all__ = ["CharacterExport", "MorphTargets", "ExtraMesh", "MorphAnimation", "Scene", "SPARSE_TOLERANCE"]

#: Deltas at most this long (metres in export space) count as "does not move" for sparse storage.
SPARSE_TOLERANCE = 1e-7


@dataclass(frozen=True)
class MorphAnimation:
    """Morph-target weights over time (a glTF animation of node ``weights``).

    Attributes
    ----------
    times : (f,) float64
        Key times in seconds, strictly increasing.
    weights : (f, K) float64
        Weight of each named target at each key.
    names : tuple of str
        The ``K`` target names (targets of the mesh not named here stay at 0).
    name : str
        Animation name.
    rotations : (f, 4) float64, optional
        Rotation of the root node at each key, unit quaternions ``(x, y, z, w)`` in export space
        (glTF's order): the head's motion beside the expression.
    translations : (f, 3) float64, optional
        Translation of the root node at each key, export units (metres).
    """

    times: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    name: str = "expressions"
    rotations: np.ndarray | None = None
    translations: np.ndarray | None = None

    def __post_init__(self):
        t, w = np.asarray(self.times, np.float64), np.asarray(self.weights, np.float64)
        if t.ndim != 1 or len(t) == 0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
            raise ValueError("animation times must be a non-empty, strictly increasing (f,) array")
        if w.shape != (len(t), len(self.names)) or not np.all(np.isfinite(w)):
            raise ValueError(f"animation weights must be finite ({len(t)}, {len(self.names)}), got {w.shape}")
        for label, value, width in (("rotations", self.rotations, 4), ("translations", self.translations, 3)):
            if value is not None:
                v = np.asarray(value, np.float64)
                if v.shape != (len(t), width) or not np.all(np.isfinite(v)):
                    raise ValueError(f"animation {label} must be finite ({len(t)}, {width}), got {v.shape}")
        if self.rotations is not None and np.any(np.abs(np.linalg.norm(self.rotations, axis=1) - 1) > 1e-3):
            raise ValueError("animation rotations must be unit quaternions (x, y, z, w)")


@dataclass(frozen=True)
class MorphTargets:
    """Named blendshapes of one mesh, as :class:`lifelike.rig.transfer.Rig` holds them.

    A ``Rig`` (or a video rig's ``Template``) can be given wherever a ``MorphTargets`` is asked
    for: the writers read only ``names`` and ``deltas``.

    Attributes
    ----------
    names : tuple of str
        The ``K`` names.
    deltas : (K, n, 3) float
        Position deltas ``d(alpha)`` per name (Eq. (4.7): ``v(alpha) = v(0) + d(alpha)``).
    """

    names: tuple[str, ...]
    deltas: np.ndarray

    @classmethod
    def of(cls, targets: Mapping[str, np.ndarray], n: int | None = None) -> "MorphTargets":
        """The targets of a ``{name: (n, 3) delta}`` mapping, in its order (``n`` when it is empty)."""
        names = tuple(str(k) for k in targets)
        if not names:
            return cls((), np.zeros((0, n or 0, 3)))
        return cls(names, np.stack([np.asarray(d) for d in targets.values()]))


@dataclass(frozen=True)
class ExtraMesh:
    """One more triangle mesh of an export (the viewer's ``coarse`` face, the head's eyes and teeth).

    Attributes
    ----------
    name : str
        The mesh's (and its node's) name.
    mesh : Mesh
        In the export's space (image space when the export has a ``transform``).
    deltas : (K, n_i, 3) float, optional
        Its deltas for each of the export's ``rig.names`` (None: it does not move).
    """

    name: str
    mesh: Mesh
    deltas: np.ndarray | None = None


@dataclass(frozen=True)
class CharacterExport:
    """Everything a writer can put into a character's file (GLB or USD).

    Each writer takes what its format holds: the GLB embeds ``base_color`` and ``normal_map``,
    carries ``extra_meshes`` and ``extras``; USD refers to the image files (``texture_file``,
    ``normal_map_file``, ``displacement_file``; a ``.usdz`` packs them).

    Attributes
    ----------
    mesh : Mesh
        Image-space face (or head) mesh; vertex order is kept. ``normals`` and ``uv`` (v up) are
        written when present.
    transform : ExportTransform, optional
        Image space -> metres, Y up (:func:`lifelike.io.units.export_transform`); None writes
        coordinates as they are. Deltas and strand widths are mapped with it too.
    name : str
        Name of the root node (GLB) or the SkelRoot (USD) and the face mesh.
    rig : MorphTargets or Rig, optional
        The mesh's blendshapes: morph targets named in the GLB's ``targetNames``, UsdSkel
        BlendShapes in USD; sparse where most vertices stay still.
    strands : Strands, optional
        Hair: a GLB ``LINES`` primitive with ``_WIDTH`` and ``_REGION`` (and ``COLOR_0`` when
        ``strands.colors`` is given); USD linear BasisCurves.
    strand_deltas : (K, P, 3) float, optional
        Strand point deltas for each of ``rig.names`` (Eq. (5.1)): one weight moves skin and hair.
    hair_color : (3,) float
        The hair material's colour (linear RGB).
    animation : MorphAnimation, optional
        Weights over time for the targets by name (and the root's motion).
    extra_meshes : tuple of ExtraMesh
        More meshes (GLB only), textured with ``base_color`` when they have ``uv``.
    extras : dict
        JSON data stored in the GLB scene's extras.
    base_color, normal_map : GltfTexture, optional
        The GLB's skin material: base colour (the photo) and tangent-space normal map (with it,
        TANGENT is written). Both need ``mesh.uv``.
    texture_file, normal_map_file, displacement_file : path-like, optional
        The USD skin material's images: diffuse colour, tangent-space normal map (read raw,
        ``2 c - 1``) and displacement (red channel, ``value * displacement_scale +
        displacement_bias`` metres along the normal, ``value`` the *normalised* texel in [0, 1]).
    displacement_scale, displacement_bias : float
    sparse : bool
        Store a morph target sparse where that is smaller (False: always dense, for importers
        without sparse accessors: ``--dense-morphs``).
    sparse_tolerance : float
        Delta length (export units) below which a vertex counts as not moving.
    morph_normals : bool
        GLB: also store NORMAL deltas per target, so viewers that use them (three.js) shade an
        expression with its own normals (Blender recomputes normals and ignores them).
    """

    mesh: Mesh
    transform: ExportTransform | None = None
    name: str = "character"
    rig: MorphTargets | Rig | None = None
    strands: Strands | None = None
    strand_deltas: np.ndarray | None = None
    hair_color: tuple[float, float, float] = (0.08, 0.06, 0.05)
    animation: MorphAnimation | None = None
    extra_meshes: tuple[ExtraMesh, ...] = ()
    extras: dict = field(default_factory=dict)
    base_color: GltfTexture | None = None
    normal_map: GltfTexture | None = None
    texture_file: os.PathLike | str | None = None
    normal_map_file: os.PathLike | str | None = None
    displacement_file: os.PathLike | str | None = None
    displacement_scale: float = 1.0
    displacement_bias: float = 0.0
    sparse: bool = True
    sparse_tolerance: float = SPARSE_TOLERANCE
    morph_normals: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        """The blendshape names (empty without a rig)."""
        return () if self.rig is None else tuple(self.rig.names)

    def targets(self) -> dict[str, np.ndarray]:
        """``{name: (n, 3) delta}`` of the mesh, in the rig's order."""
        return {} if self.rig is None else {n: self.rig.deltas[k] for k, n in enumerate(self.rig.names)}

    def strand_targets(self) -> dict[str, np.ndarray]:
        """``{name: (P, 3) delta}`` of the strands (empty without strand deltas)."""
        if self.strand_deltas is None:
            return {}
        return {n: self.strand_deltas[k] for k, n in enumerate(self.names)}


@dataclass(frozen=True)
class Scene:
    """What a reader found in a file (coordinates as in the file, node transforms applied).

    Both :func:`lifelike.io.gltf.read_glb` and :func:`lifelike.io.usd.read_usd` return it.

    Attributes
    ----------
    mesh : Mesh
        The triangle mesh (the one with the most morph targets or blendshapes; glTF primitives
        merged, USD polygons fanned).
    morph_targets : dict of str -> (n, 3) float64
        Position deltas by name, in the file's order.
    strands : Strands or None
        Hair from a glTF ``LINES`` primitive (widths from ``_WIDTH``, region from ``_REGION``) or
        a linear USD ``BasisCurves``.
    strand_morph_targets : dict of str -> (P, 3) float64
    animation : MorphAnimation or None
        The first animation of the mesh's node weights (glTF; None from USD).
    extras : dict
        The glTF scene's extras; from USD ``metersPerUnit`` and ``upAxis``.
    images : tuple of bytes
        The encoded images of a glTF file (empty from USD).
    """

    mesh: Mesh
    morph_targets: dict = field(default_factory=dict)
    strands: Strands | None = None
    strand_morph_targets: dict = field(default_factory=dict)
    animation: MorphAnimation | None = None
    extras: dict = field(default_factory=dict)
    images: tuple = ()

