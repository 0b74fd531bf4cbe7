"""The OpenUSD reader: a rig's mesh, its UsdSkel blendshapes and its BasisCurves."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from lifelike.errors import LifelikeError, MeshInputError, TemplateError
from lifelike.io._validate import existing_file, polygon_fans, validate_mesh
from lifelike.io.scene import Scene
from lifelike.types import Mesh, Strands

__all__ = ["read_usd"]


def read_usd(path: os.PathLike | str, *, require_targets: bool = False, drop_degenerate: bool = False) -> Scene:
    """Read a USD rig (``.usd``, ``.usda``, ``.usdc``, ``.usdz``): mesh, blendshapes, curves.

    The mesh is the ``UsdGeom.Mesh`` with the most UsdSkel blendshapes (then the most points);
    polygons are fanned into triangles and its local-to-world transform applied (offsets get its
    linear part). Strands come from the first linear ``BasisCurves`` (widths per vertex or
    constant; ``primvars:region`` when present), with their blendshapes. Inbetween shapes are
    ignored. Coordinates stay in the stage's units (see ``metersPerUnit`` in the file).

    Parameters
    ----------
    path : path-like
    require_targets : bool
        The file is an expression template: it must have blendshapes.
    drop_degenerate : bool
        Drop degenerate triangles with a warning instead of raising.

    Returns
    -------
    Scene
        The same result type as :func:`lifelike.io.gltf.read_glb` (``animation`` is None,
        ``extras`` holds ``metersPerUnit`` and ``upAxis``).

    Raises
    ------
    InputFileError, MeshInputError, TemplateError
        Missing file; not USD or no mesh; ``require_targets`` and no blendshapes.
    """
    path = existing_file(path)
    try:
        scene = _read_stage(path)
        mesh = validate_mesh(scene.mesh, path, drop_degenerate=drop_degenerate)
    except LifelikeError:
        raise
    except Exception as exc:  # usd-core raises Tf.ErrorException and friends on malformed files
        raise MeshInputError(f"{path}: not a readable USD rig ({type(exc).__name__}: {str(exc)[:200]}); re-export the file") from exc
    if require_targets and not scene.morph_targets:
        raise TemplateError(f"{path}: the mesh has no UsdSkel blendshapes; an expression template needs one per expression")
    return dataclasses.replace(scene, mesh=mesh)


def _read_stage(path: Path) -> Scene:
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise MeshInputError(f"{path}: usd-core cannot open the file; give a USD file")
    time = Usd.TimeCode.Default()
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise MeshInputError(f"{path}: no UsdGeom.Mesh in the stage; give a file with a mesh")

    def n_shapes(mesh) -> int:
        binding = UsdSkel.BindingAPI(mesh.GetPrim())
        return len(binding.GetBlendShapesAttr().Get() or []) if binding.GetBlendShapesAttr() else 0

    mesh = max(meshes, key=lambda m: (n_shapes(m), len(m.GetPointsAttr().Get(time) or [])))
    world = np.array(mesh.ComputeLocalToWorldTransform(time), np.float64).T  # Gf is row-vector
    points = _placed(np.array(mesh.GetPointsAttr().Get(time), np.float64), world)
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get(time), np.int64)
    indices = np.array(mesh.GetFaceVertexIndicesAttr().Get(time), np.int64)
    if counts.sum() != len(indices):
        raise MeshInputError(f"{path}: faceVertexCounts do not add up to faceVertexIndices; the file is corrupt")
    if mesh.GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded:
        starts = np.repeat(np.cumsum(counts) - counts, counts)
        indices = indices[2 * starts + np.repeat(counts, counts) - 1 - np.arange(len(indices))]  # reverse each polygon
    triangles = polygon_fans(indices + 1, counts, len(points))
    uv = None
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    if st and st.HasValue() and st.GetInterpolation() in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
        values = np.array(st.ComputeFlattened(time), np.float64)
        uv = values if values.shape == (len(points), 2) else None
    targets = _blendshapes(stage, mesh.GetPrim(), len(points), world)
    strands, strand_targets = _curves(stage, time)
    extras = {"metersPerUnit": UsdGeom.GetStageMetersPerUnit(stage), "upAxis": str(UsdGeom.GetStageUpAxis(stage))}
    return Scene(Mesh(points, triangles, None, uv), targets, strands, strand_targets, None, extras, ())


def _placed(points: np.ndarray, world: np.ndarray, offsets: bool = False) -> np.ndarray:
    linear = points @ world[:3, :3].T
    return linear if offsets else linear + world[:3, 3]


def _blendshapes(stage, prim, n: int, world: np.ndarray) -> dict[str, np.ndarray]:
    from pxr import UsdSkel

    binding = UsdSkel.BindingAPI(prim)
    names = list(binding.GetBlendShapesAttr().Get() or []) if binding.GetBlendShapesAttr() else []
    targets = binding.GetBlendShapeTargetsRel().GetTargets() if binding.GetBlendShapeTargetsRel() else []
    out = {}
    for name, target in zip(names, targets):
        shape = UsdSkel.BlendShape(stage.GetPrimAtPath(target))
        offsets = np.array(shape.GetOffsetsAttr().Get() or [], np.float64).reshape(-1, 3)
        delta = np.zeros((n, 3))
        if shape.GetPointIndicesAttr().HasAuthoredValue():
            index = np.array(shape.GetPointIndicesAttr().Get(), np.int64)
            if len(index) != len(offsets) or (len(index) and (index.min() < 0 or index.max() >= n)):
                raise ValueError(f"blendshape {name!r}: pointIndices do not match its offsets or the mesh")
            delta[index] = offsets
        elif len(offsets) == n:
            delta = offsets
        else:
            raise ValueError(f"blendshape {name!r} has {len(offsets)} offsets for {n} points")
        out[str(name)] = _placed(delta, world, offsets=True)
    return out


def _curves(stage, time):
    from pxr import UsdGeom, UsdSkel

    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.BasisCurves):
            continue
        curves = UsdGeom.BasisCurves(prim)
        world = np.array(curves.ComputeLocalToWorldTransform(time), np.float64).T
        points = _placed(np.array(curves.GetPointsAttr().Get(time), np.float64), world)
        counts = np.array(curves.GetCurveVertexCountsAttr().Get(time), np.int64)
        widths = np.array(curves.GetWidthsAttr().Get(time) or [0.0], np.float64)
        scale = float(np.cbrt(abs(np.linalg.det(world[:3, :3])))) or 1.0
        widths = (widths if len(widths) == len(points) else np.full(len(points), widths[0])) * scale
        region = UsdGeom.PrimvarsAPI(curves).GetPrimvar("region")
        labels = np.array(region.Get(time), np.int64) if region and region.HasValue() else np.zeros(len(counts), np.int64)
        strands = Strands(points, counts, widths, labels if len(labels) == len(counts) else np.zeros(len(counts), np.int64))
        return strands, _blendshapes(stage, prim, len(points), world)
    return None, {}
