"""Run inside Python with bpy (Blender as a module): import a lifelike output folder's
character.glb and character.usdz, report their objects (vertices, shape keys) as JSON.

    python tests/blender_check.py OUTDIR
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import bpy
import numpy as np


def _coordinates(obj) -> np.ndarray:
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    coords = np.array([v.co[:] for v in mesh.vertices])
    evaluated.to_mesh_clear()
    return coords


def _mesh_report(obj) -> dict:
    keys = obj.data.shape_keys.key_blocks if obj.data.shape_keys else []
    report = {"name": obj.name, "vertices": len(obj.data.vertices), "edges": len(obj.data.edges),
              "faces": len(obj.data.polygons), "shape_keys": [k.name for k in keys]}
    if "jawOpen" in report["shape_keys"]:
        rest = _coordinates(obj)
        keys["jawOpen"].value = 1.0
        bpy.context.view_layer.update()
        opened = _coordinates(obj)
        keys["jawOpen"].value = 0.0
        moved = np.linalg.norm(opened - rest, axis=1)
        report["jaw_open_max_m"] = float(moved.max())
        report["jaw_open_moved_centroid_z"] = float(rest[moved > 0.5 * moved.max()][:, 2].mean())
        report["z_range"] = [float(rest[:, 2].min()), float(rest[:, 2].max())]
    return report


def main(outdir: str) -> None:
    out = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(Path(outdir) / "character.glb"))
    out["glb"] = [_mesh_report(o) for o in bpy.data.objects if o.type == "MESH"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=str(Path(outdir) / "character.usdz"))
    out["usd"] = [{"name": o.name, "type": o.type,
                   "vertices": len(o.data.vertices) if o.type == "MESH" else 0,
                   "shape_keys": [k.name for k in o.data.shape_keys.key_blocks] if getattr(o.data, "shape_keys", None) else []}
                  for o in bpy.data.objects]
    print("BLENDER-REPORT " + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
