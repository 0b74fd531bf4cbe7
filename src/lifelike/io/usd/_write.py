"""The OpenUSD writer (``.usda`` text, ``.usdz`` package) with UsdSkel blendshapes.

Layout of the stage (metres, Y up, ``defaultPrim`` = the SkelRoot)::

    /<name>                 SkelRoot
        Skeleton            UsdSkel.Skeleton, one joint "root"; skel:animationSource -> Animation
        Animation           UsdSkel.Animation: blendShapes + blendShapeWeights (time samples)
        face                UsdGeom.Mesh: points, faceVertexCounts/Indices, normals, primvars:st;
            <shape>         UsdSkel.BlendShape: offsets (+ pointIndices when sparse)
        hair                UsdGeom.BasisCurves (linear): curveVertexCounts, widths per vertex,
            <shape>         primvars:region (per curve), and the same blendshapes
        Looks/skin          UsdPreviewSurface: diffuseColor <- texture, normal <- normal map,
                            displacement <- displacement map
        Looks/hair

Both geometries are bound to the skeleton with SkelBindingAPI, so any UsdSkel consumer (usdview,
Blender, Houdini, Omniverse) deforms skin and hair with one set of weights.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from lifelike.io._validate import check_strands
from lifelike.io.atomic import atomic_path
from lifelike.io.scene import CharacterExport, MorphAnimation
from lifelike.types import Mesh, Strands

__all__ = ["write_usd", "TIME_CODES_PER_SECOND"]

logger = logging.getLogger(__name__)

TIME_CODES_PER_SECOND = 24.0


def write_usd(path: os.PathLike | str, export: CharacterExport) -> Path:
    """Write ``export`` as USD: ``.usda`` (text) or ``.usdz`` (package with its textures).

    The mesh (``normals`` and ``uv`` as ``primvars:st``, v up, when present), the rig as UsdSkel
    BlendShapes (Eq. (4.7); sparse, with ``pointIndices``, when most vertices do not move), the
    strands as linear BasisCurves (``widths`` per vertex in metres, ``primvars:region`` per
    curve) with their deltas under the same names (Eq. (5.1)), and the skin material of the
    export's image files (``texture_file``, ``normal_map_file``, ``displacement_file``: written
    relative to the USD file when they lie below its folder; a ``.usdz`` packs them). The
    animation's weights and root motion become time samples at :data:`TIME_CODES_PER_SECOND`;
    without one the Animation holds all weights at 0. The GLB-only parts of the export
    (``base_color``, ``normal_map``, ``extra_meshes``, ``extras``) are not written.

    Parameters
    ----------
    path : path-like
        ``.usda``, ``.usdc``, ``.usd`` or ``.usdz``; written atomically.
    export : CharacterExport

    Returns
    -------
    Path
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".usda", ".usdc", ".usd", ".usdz"):
        raise ValueError(f"{path}: USD files end in .usda, .usdc, .usd or .usdz")
    package = suffix == ".usdz"
    folder = Path(tempfile.mkdtemp(prefix=".usdz-", dir=path.parent)) if package else path.parent
    try:
        stage, names = _stage(export, folder, package)
        _save(stage, path, folder, package)
    finally:
        if package:
            shutil.rmtree(folder, ignore_errors=True)
    logger.info("wrote %s: %d vertices, %d blendshapes", path, len(export.mesh.vertices), len(names))
    return path


def _stage(export: CharacterExport, folder: Path, package: bool):
    """The in-memory stage of ``export`` (its textures copied into ``folder`` for a package) and
    the blendshape names its Animation drives."""
    from pxr import Usd, UsdGeom, UsdSkel

    tf = export.transform
    root_name = _identifier(export.name)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdSkel.Root.Define(stage, f"/{root_name}")
    stage.SetDefaultPrim(root.GetPrim())
    names = list(export.names)
    skeleton = _skeleton(stage, f"/{root_name}", names, export.animation)
    textures = {"diffuse": export.texture_file, "normal": export.normal_map_file, "displacement": export.displacement_file}
    assets = {k: _asset(Path(v), folder, package) for k, v in textures.items() if v is not None}
    looks = f"/{root_name}/Looks"
    skin = _skin_material(stage, f"{looks}/skin", assets, export.displacement_scale, export.displacement_bias)
    face = _face(stage, f"/{root_name}/face", export.mesh, tf)
    _bind_material(face.GetPrim(), skin)
    storage = (export.sparse_tolerance, export.sparse)
    _bind(stage, face.GetPrim(), skeleton, export.targets(), tf, storage, len(export.mesh.vertices))
    strands = export.strands
    if strands is not None and strands.n_strands:
        hair = _hair(stage, f"/{root_name}/hair", strands, tf)
        _bind_material(hair.GetPrim(), _plain_material(stage, f"{looks}/hair", export.hair_color))
        _bind(stage, hair.GetPrim(), skeleton, export.strand_targets(), tf, storage, len(strands.points))
    if export.animation is not None:
        stage.SetTimeCodesPerSecond(TIME_CODES_PER_SECOND)
        codes = np.asarray(export.animation.times, np.float64) * TIME_CODES_PER_SECOND
        stage.SetStartTimeCode(float(codes[0]))
        stage.SetEndTimeCode(float(codes[-1]))
    stage.GetRootLayer().documentation = ""
    return stage, names


def _save(stage, path: Path, folder: Path, package: bool) -> None:
    """Export the stage's root layer to ``path`` atomically (a ``.usdz`` through ``folder``)."""
    from pxr import Sdf, UsdUtils

    layer = stage.GetRootLayer()
    if package:
        inner = folder / f"{path.stem}.usdc"
        layer.Export(str(inner))
        for file in folder.iterdir():  # the zip records file times: fix them for the same bytes
            os.utime(file, (315532800, 315532800))
        with atomic_path(path) as tmp:
            if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(tmp)):
                raise OSError(f"usd-core could not package {path}")
    else:
        with atomic_path(path) as tmp:
            if not layer.Export(str(tmp), args={"format": "usda"} if path.suffix.lower() == ".usda" else {}):
                raise OSError(f"usd-core could not write {path}")


def _identifier(name: str) -> str:
    ident = re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "_"
    return "_" + ident if ident[0].isdigit() else ident


def _vec3f(array: np.ndarray):
    from pxr import Vt

    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(array, dtype=np.float32))


def _skeleton(stage, root: str, names: list[str], animation: MorphAnimation | None):
    """The Skeleton (one joint) and its Animation holding the blendshape weights."""
    from pxr import Gf, Vt, UsdSkel

    skeleton = UsdSkel.Skeleton.Define(stage, f"{root}/Skeleton")
    skeleton.CreateJointsAttr(["root"])
    skeleton.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1.0)]))
    skeleton.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1.0)]))
    anim = UsdSkel.Animation.Define(stage, f"{root}/Animation")
    anim.CreateJointsAttr(["root"])
    anim.CreateTranslationsAttr(Vt.Vec3fArray([Gf.Vec3f(0.0)]))
    anim.CreateRotationsAttr(Vt.QuatfArray([Gf.Quatf(1.0)]))
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1.0)]))
    anim.CreateBlendShapesAttr(names)
    weights = anim.CreateBlendShapeWeightsAttr()
    weights.Set(Vt.FloatArray(len(names)))
    if animation is not None:
        unknown = [k for k in animation.names if k not in names]
        if unknown:
            raise ValueError(f"animation names {unknown[:5]} are not blendshapes")
        column = {k: i for i, k in enumerate(animation.names)}
        for time, row in zip(animation.times, np.asarray(animation.weights, np.float64)):
            values = [float(row[column[k]]) if k in column else 0.0 for k in names]
            weights.Set(Vt.FloatArray(values), float(time) * TIME_CODES_PER_SECOND)
        _root_motion(anim, animation)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    return skeleton


def _root_motion(anim, animation: MorphAnimation) -> None:
    """The root joint's rotation and translation over time (the head's motion; every point is
    bound to the root with weight 1, so the whole character moves with it)."""
    from pxr import Gf, Vt

    codes = np.asarray(animation.times, np.float64) * TIME_CODES_PER_SECOND
    if animation.rotations is not None:
        attr = anim.GetRotationsAttr()
        for code, (x, y, z, w) in zip(codes, np.asarray(animation.rotations, np.float64)):
            attr.Set(Vt.QuatfArray([Gf.Quatf(float(w), Gf.Vec3f(float(x), float(y), float(z)))]), float(code))
    if animation.translations is not None:
        attr = anim.GetTranslationsAttr()
        for code, shift in zip(codes, np.asarray(animation.translations, np.float64)):
            attr.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, shift))]), float(code))


def _face(stage, prim_path: str, mesh: Mesh, tf):
    from pxr import Sdf, UsdGeom, Vt

    vertices = np.asarray(mesh.vertices, np.float64)
    triangles = np.asarray(mesh.triangles, np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"mesh must have (n, 3) vertices and (m, 3) triangles, got {vertices.shape}, {triangles.shape}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise ValueError("mesh.triangles index vertices that do not exist")
    points = vertices if tf is None else tf.apply(vertices)
    geom = UsdGeom.Mesh.Define(stage, prim_path)
    geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    geom.CreatePointsAttr(_vec3f(points))
    geom.CreateExtentAttr(_vec3f(np.stack([points.min(axis=0), points.max(axis=0)])))
    geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, np.int32)))
    geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(triangles.reshape(-1).astype(np.int32)))
    if mesh.normals is not None:
        normals = np.asarray(mesh.normals, np.float64)
        geom.CreateNormalsAttr(_vec3f(normals if tf is None else tf.apply_vectors(normals)))
        geom.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    if mesh.uv is not None:
        st = UsdGeom.PrimvarsAPI(geom).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(mesh.uv, dtype=np.float32)))
    return geom


def _hair(stage, prim_path: str, strands: Strands, tf):
    from pxr import Sdf, UsdGeom, Vt

    check_strands(strands)
    points = np.asarray(strands.points, np.float64)
    counts = np.asarray(strands.counts, np.int64)
    points = points if tf is None else tf.apply(points)
    widths = np.asarray(strands.widths, np.float64) if tf is None else tf.apply_lengths(strands.widths)
    curves = UsdGeom.BasisCurves.Define(stage, prim_path)
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curves.CreatePointsAttr(_vec3f(points))
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
    curves.CreateWidthsAttr(Vt.FloatArray.FromNumpy(widths.astype(np.float32)))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    curves.CreateExtentAttr(_vec3f(np.stack([points.min(axis=0), points.max(axis=0)])))
    region = UsdGeom.PrimvarsAPI(curves).CreatePrimvar("region", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform)
    region.Set(Vt.IntArray.FromNumpy(np.asarray(strands.region).astype(np.int32)))
    colors = np.asarray(strands.colors, np.float64)
    if colors.shape == (len(counts), 3):
        # Per-curve colour sampled from the photo (linear RGB).
        display = curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
        display.Set(_vec3f(colors))
    return curves


def _bind(stage, prim, skeleton, deltas: dict, tf, storage: tuple[float, bool], n: int) -> None:
    """SkelBindingAPI on ``prim``: the skeleton, one constant joint influence and the blendshapes."""
    from pxr import Gf, UsdSkel, Vt

    binding = UsdSkel.BindingAPI.Apply(prim)
    binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([0]))
    binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    if not deltas:
        return
    tolerance, sparse = storage
    targets, used = [], set()
    for key, delta in deltas.items():
        d = np.asarray(delta, np.float64)
        if d.shape != (n, 3) or not np.all(np.isfinite(d)):
            raise ValueError(f"blendshape {key!r} must be finite ({n}, 3), got {d.shape}")
        d = d if tf is None else tf.apply_offsets(d)
        prim_name = _identifier(key)
        while prim_name in used:
            prim_name += "_"
        used.add(prim_name)
        shape = UsdSkel.BlendShape.Define(stage, prim.GetPath().AppendChild(prim_name))
        moving = np.flatnonzero(np.linalg.norm(d, axis=1) > tolerance)
        if sparse and len(moving) * 16 < n * 12:  # sparse: 12 bytes per offset + 4 per index
            shape.CreateOffsetsAttr(_vec3f(d[moving]))
            shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moving.astype(np.int32)))
        else:
            shape.CreateOffsetsAttr(_vec3f(d))
        targets.append(shape.GetPath())
    binding.CreateBlendShapesAttr(list(deltas))
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)


def _asset(source: Path, folder: Path, package: bool) -> str:
    """The asset path to write for an image file (copied into the package for .usdz)."""
    if not source.is_file():
        raise FileNotFoundError(f"texture {source} does not exist")
    if package:
        target = folder / source.name
        shutil.copyfile(source, target)
        return f"./{source.name}"
    try:
        return "./" + source.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        return source.resolve().as_posix()


def _skin_material(stage, prim_path: str, assets: dict, scale: float, bias: float):
    from pxr import Gf, Sdf, UsdShade

    material = UsdShade.Material.Define(stage, prim_path)
    surface = UsdShade.Shader.Define(stage, f"{prim_path}/surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.7)
    surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    if not assets:
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.8, 0.6, 0.5))
        return material
    reader = UsdShade.Shader.Define(stage, f"{prim_path}/st")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)

    def texture(key: str, space: str, scale4=None, bias4=None):
        shader = UsdShade.Shader.Define(stage, f"{prim_path}/{key}Texture")
        shader.CreateIdAttr("UsdUVTexture")
        shader.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(assets[key]))
        shader.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        shader.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(space)
        for label, value in (("scale", scale4), ("bias", bias4)):
            if value is not None:
                shader.CreateInput(label, Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*value))
        return shader

    if "diffuse" in assets:
        rgb = texture("diffuse", "sRGB").CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
    if "normal" in assets:
        rgb = texture("normal", "raw", (2, 2, 2, 1), (-1, -1, -1, 0)).CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        surface.CreateInput("normal", Sdf.ValueTypeNames.Normal3f).ConnectToSource(rgb)
    if "displacement" in assets:
        r = texture("displacement", "raw", (scale,) * 4, (bias,) * 4).CreateOutput("r", Sdf.ValueTypeNames.Float)
        surface.CreateInput("displacement", Sdf.ValueTypeNames.Float).ConnectToSource(r)
        material.CreateDisplacementOutput().ConnectToSource(surface.ConnectableAPI(), "displacement")
    return material


def _plain_material(stage, prim_path: str, color):
    from pxr import Gf, Sdf, UsdShade

    material = UsdShade.Material.Define(stage, prim_path)
    surface = UsdShade.Shader.Define(stage, f"{prim_path}/surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*map(float, color)))
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.6)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    return material


def _bind_material(prim, material) -> None:
    """Bind ``material`` to ``prim`` (MaterialBindingAPI)."""
    from pxr import UsdShade

    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)
