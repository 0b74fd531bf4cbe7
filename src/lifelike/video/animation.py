"""The captured performance as a GLB: the rig's morph targets, their weights over time, and the
head's rotation as the root node's rotation (with the translation that keeps the head's centre in
place, so it turns about itself, not about the file's origin). Three.js and Blender play both.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from scipy.spatial.transform import Rotation

from lifelike.io.gltf import write_glb
from lifelike.io.scene import CharacterExport, MorphAnimation, MorphTargets
from lifelike.types import Mesh

__all__ = ["write_animation_glb", "write_animation_usd", "root_motion"]

#: Image space (y down, z away) <-> export space (Y up, +Z toward the viewer): ``C R C``.
_EXPORT = np.diag([1.0, -1.0, -1.0])


def root_motion(head_rotations: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root-node keys for image-space head rotations ``(f, 3, 3)`` (a performance's, relative to
    its neutral frame) about ``centre (3,)`` in export space: quaternions ``(f, 4)`` x, y, z, w and
    translations ``(f, 3)`` with ``x' = R x + (c - R c)``."""
    export = _EXPORT @ np.asarray(head_rotations, np.float64) @ _EXPORT
    c = np.asarray(centre, np.float64)
    return Rotation.from_matrix(export).as_quat(), c - export @ c


def _performance_export(rig, performance, yup: bool | None, transform) -> CharacterExport:
    """The rig's rest mesh with its blendshapes and the performance as a :class:`MorphAnimation`
    (weights, root rotation and translation), shared by the GLB and USD writers."""
    yup = type(rig).__name__ == "Template" if yup is None else yup
    names = tuple(str(n) for n in rig.names)
    if tuple(performance.names) != names:
        raise ValueError("the performance was solved for another rig (blendshape names differ)")
    mesh = Mesh(vertices=np.asarray(rig.rest.vertices, np.float64), triangles=rig.rest.triangles,
                uv=getattr(rig.rest, "uv", None))
    times = np.asarray(performance.times, np.float64)
    times = times - times[0]
    tf = None if yup else transform
    centre = mesh.vertices.mean(axis=0)
    quaternions, shifts = root_motion(performance.head_rotations, centre if tf is None else tf.apply(centre))
    animation = MorphAnimation(times=times, weights=np.asarray(performance.weights, np.float64), names=names,
                               name="performance", rotations=quaternions, translations=shifts)
    return CharacterExport(mesh, transform=tf, rig=MorphTargets(names, np.asarray(rig.deltas)), animation=animation)


def write_animation_glb(path: str | os.PathLike, rig, performance, *, yup: bool | None = None, transform=None) -> Path:
    """Write ``rig`` with its blendshapes and ``performance``'s weights as an animation.

    Parameters
    ----------
    path : str or Path
    rig : Rig or Template
    performance : Performance
        Its ``names`` must be the rig's.
    yup : bool, optional
        The rig is Y up / facing +Z in metres (default: True for a ``Template``): written as it is.
        Otherwise (an image-space rig) give ``transform``
        (:func:`lifelike.io.units.export_transform`).
    transform : ExportTransform, optional

    The head's rotation per frame (``performance.head_rotations``) animates the root node about
    the rest mesh's centroid (:func:`root_motion`).
    """
    return write_glb(path, _performance_export(rig, performance, yup, transform))


def write_animation_usd(path: str | os.PathLike, rig, performance, *, yup: bool | None = None,
                        transform=None) -> Path:
    """The same as :func:`write_animation_glb` as OpenUSD (``animation.usda``): UsdSkel
    blendshapes with their weights over time, and the head's motion as the root joint's rotation
    and translation samples (:func:`lifelike.io.usd.write_usd`)."""
    from lifelike.io.usd import write_usd  # noqa: PLC0415

    return write_usd(path, replace(_performance_export(rig, performance, yup, transform), name="performance"))
