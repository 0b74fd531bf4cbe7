"""The captured performance as a GLB: the rig's morph targets plus a morph-weight animation.

glTF cannot hold a per-frame head rotation on morph targets alone, so the head rotation goes to the
Live Link CSV; the GLB animates the expression (three.js and Blender play node ``weights``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lifelike.io.gltf import MorphAnimation, write_glb
from lifelike.types import Mesh

__all__ = ["write_animation_glb"]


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
    """
    yup = type(rig).__name__ == "Template" if yup is None else yup
    names = tuple(str(n) for n in rig.names)
    if tuple(performance.names) != names:
        raise ValueError("the performance was solved for another rig (blendshape names differ)")
    mesh = Mesh(vertices=np.asarray(rig.rest.vertices, np.float64), triangles=rig.rest.triangles,
                uv=getattr(rig.rest, "uv", None))
    targets = {n: np.asarray(d, np.float64) for n, d in zip(names, rig.deltas)}
    times = np.asarray(performance.times, np.float64)
    times = times - times[0]
    animation = MorphAnimation(times=times, weights=np.asarray(performance.weights, np.float64), names=names,
                               name="performance")
    return write_glb(path, mesh, transform=None if yup else transform, morph_targets=targets, animation=animation)
