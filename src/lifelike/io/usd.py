"""OpenUSD writer (``.usda`` text, ``.usdz`` package) with UsdSkel blendshapes (issues 4, 5, 7).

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

import dataclasses
import logging
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from lifelike.io.atomic import atomic_path
from lifelike.io.gltf import SPARSE_TOLERANCE, MorphAnimation
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh, Strands

__all__ = ["write_usd", "read_usd", "TIME_CODES_PER_SECOND"]

logger = logging.getLogger(__name__)

TIME_CODES_PER_SECOND = 24.0


def write_usd(
    path: os.PathLike | str,
    mesh: Mesh,
    *,
    transform: ExportTransform | None = None,
    texture_path: os.PathLike | str | None = None,
    normal_map_path: os.PathLike | str | None = None,
    displacement_map_path: os.PathLike | str | None = None,
    displacement_scale: float = 1.0,
    displacement_bias: float = 0.0,
    blendshapes: dict[str, np.ndarray] | None = None,
    strands: Strands | None = None,
    strand_blendshapes: dict[str, np.ndarray] | None = None,
    animation: MorphAnimation | None = None,
    name: str = "character",
    hair_color: tuple[float, float, float] = (0.08, 0.06, 0.05),
    sparse_tolerance: float = SPARSE_TOLERANCE,
    sparse: bool = True,
) -> Path:
    """Write the character as USD: ``.usda`` (text) or ``.usdz`` (package with its textures).

    Parameters
    ----------
    path : path-like
        ``.usda``, ``.usdc``, ``.usd`` or ``.usdz``; written atomically.
    mesh : Mesh
        Image-space face mesh (vertex order kept); ``normals`` and ``uv`` (``primvars:st``, v up)
        are written when present.
    transform : ExportTransform, optional
        Image space -> metres, Y up; None writes coordinates as they are.
    texture_path, normal_map_path, displacement_map_path : path-like, optional
        Image files of the skin material: diffuse colour (the photo), tangent-space normal map
        (read raw, ``2 c - 1``), and displacement (red channel, ``value * displacement_scale +
        displacement_bias`` metres along the normal, UsdPreviewSurface's ``displacement``, where
        ``value`` is the *normalised* texel in [0, 1]: a 16-bit count divided by 65535, an 8-bit
        one by 255). Paths are written relative to the USD file when they lie below its folder;
        a ``.usdz`` packs them.
    blendshapes : dict of str -> (n, 3) float, optional
        Image-space vertex deltas by name (Eq. (4.7)), as UsdSkel BlendShapes, sparse
        (``pointIndices``) when most vertices do not move.
    strands : Strands, optional
        Hair as linear BasisCurves, ``widths`` per vertex (metres), ``primvars:region`` per curve.
    strand_blendshapes : dict of str -> (P, 3) float, optional
        Strand point deltas (Eq. (5.1)); the same names as ``blendshapes`` drive both.
    animation : MorphAnimation, optional
        Weights over time (times in seconds, at :data:`TIME_CODES_PER_SECOND`); without it the
        Animation holds all weights at 0.
    name : str
        Name of the SkelRoot (the default prim).
    hair_color : (3,) float
    sparse_tolerance : float
        Delta length (export units) below which a point counts as not moving.
    sparse : bool
        Allow sparse (``pointIndices``) blendshapes (False: always dense, for comparison).

    Returns
    -------
    Path
    """
    from pxr import Sdf, Usd, UsdGeom, UsdSkel

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".usda", ".usdc", ".usd", ".usdz"):
        raise ValueError(f"{path}: USD files end in .usda, .usdc, .usd or .usdz")
    tf = transform
    root_name = _identifier(name)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdSkel.Root.Define(stage, f"/{root_name}")
    stage.SetDefaultPrim(root.GetPrim())

    names = list(blendshapes or {})
    hair_names = list(strand_blendshapes or {})
    all_names = names + [k for k in hair_names if k not in names]
    skeleton = _skeleton(stage, f"/{root_name}", all_names, animation)

    textures = {"diffuse": texture_path, "normal": normal_map_path, "displacement": displacement_map_path}
    package = suffix == ".usdz"
    folder = Path(tempfile.mkdtemp(prefix=".usdz-", dir=path.parent)) if package else path.parent
    try:
        assets = {k: _asset(Path(v), folder, package) for k, v in textures.items() if v is not None}
        looks = f"/{root_name}/Looks"
        skin = _skin_material(stage, f"{looks}/skin", assets, displacement_scale, displacement_bias)
        face = _face(stage, f"/{root_name}/face", mesh, tf)
        _bind_material(face.GetPrim(), skin)
        _bind(stage, face.GetPrim(), skeleton, blendshapes or {}, tf, (sparse_tolerance, sparse), len(mesh.vertices))
        if strands is not None and strands.n_strands:
            hair = _hair(stage, f"/{root_name}/hair", strands, tf)
            _bind_material(hair.GetPrim(), _plain_material(stage, f"{looks}/hair", hair_color))
            ordered = {k: strand_blendshapes[k] for k in all_names if k in (strand_blendshapes or {})}
            _bind(stage, hair.GetPrim(), skeleton, ordered, tf, (sparse_tolerance, sparse), len(strands.points))
        if animation is not None:
            stage.SetTimeCodesPerSecond(TIME_CODES_PER_SECOND)
            codes = np.asarray(animation.times, np.float64) * TIME_CODES_PER_SECOND
            stage.SetStartTimeCode(float(codes[0]))
            stage.SetEndTimeCode(float(codes[-1]))
        layer = stage.GetRootLayer()
        layer.documentation = ""
        if package:
            from pxr import UsdUtils

            inner = folder / f"{path.stem}.usdc"
            layer.Export(str(inner))
            for file in folder.iterdir():  # the zip records file times: fix them for the same bytes
                os.utime(file, (315532800, 315532800))
            with atomic_path(path) as tmp:
                if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(tmp)):
                    raise OSError(f"usd-core could not package {path}")
        else:
            with atomic_path(path) as tmp:
                if not layer.Export(str(tmp), args={"format": "usda"} if suffix == ".usda" else {}):
                    raise OSError(f"usd-core could not write {path}")
    finally:
        if package:
            shutil.rmtree(folder, ignore_errors=True)
    logger.info("wrote %s: %d vertices, %d blendshapes", path, len(mesh.vertices), len(all_names))
    return path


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

    points = np.asarray(strands.points, np.float64)
    counts = np.asarray(strands.counts, np.int64)
    if counts.sum() != len(points) or len(strands.widths) != len(points) or len(strands.region) != len(counts):
        raise ValueError("strands: counts must sum to the points, widths be per point and region per strand")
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


def read_usd(path: os.PathLike | str, *, require_targets: bool = False, drop_degenerate: bool = False):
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
        See :func:`lifelike.io.meshfile.validate_mesh`.

    Returns
    -------
    lifelike.io.gltf.GltfScene
        The same result type as :func:`lifelike.io.gltf.read_glb` (``animation`` is None,
        ``extras`` holds ``metersPerUnit`` and ``upAxis``).

    Raises
    ------
    InputFileError, MeshInputError, TemplateError
        Missing file; not USD or no mesh; ``require_targets`` and no blendshapes.
    """
    from lifelike.errors import LifelikeError, MeshInputError, TemplateError
    from lifelike.io.meshfile import _existing, validate_mesh

    path = _existing(path)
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


def _read_stage(path: Path):
    from pxr import Usd, UsdGeom, UsdSkel

    from lifelike.errors import MeshInputError
    from lifelike.io.gltf import GltfScene
    from lifelike.io.meshfile import _fans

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
    triangles = _fans(indices + 1, counts, len(points))
    uv = None
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    if st and st.HasValue() and st.GetInterpolation() in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
        values = np.array(st.ComputeFlattened(time), np.float64)
        uv = values if values.shape == (len(points), 2) else None
    targets = _blendshapes(stage, mesh.GetPrim(), len(points), world)
    strands, strand_targets = _curves(stage, time)
    extras = {"metersPerUnit": UsdGeom.GetStageMetersPerUnit(stage), "upAxis": str(UsdGeom.GetStageUpAxis(stage))}
    return GltfScene(Mesh(points, triangles, None, uv), targets, strands, strand_targets, None, extras, ())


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
