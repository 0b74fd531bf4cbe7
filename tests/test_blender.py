"""Blender (PyPI's bpy) opens the character (the whole head): shape keys by name on the skin, the
eyes, the teeth and the hair, the jaw opens the mouth, hair as edges (glTF) or curves (USD).
Skipped unless the ``blender`` extra is installed; CI installs it."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).with_name("blender_check.py")


@pytest.fixture(scope="module")
def blender_report(character_dir):
    if importlib.util.find_spec("bpy") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("bpy is not installed; make test installs lifelike[blender]")
        pytest.skip("Blender's bpy is not installed (pip install -e '.[blender]')")
    done = subprocess.run([sys.executable, str(SCRIPT), str(character_dir)], capture_output=True, text=True,
                          timeout=600)
    line = next((l for l in done.stdout.splitlines() if l.startswith("BLENDER-REPORT ")), None)
    assert done.returncode == 0 and line, done.stderr[-3000:]
    return json.loads(line[len("BLENDER-REPORT "):])


def test_glb_shape_keys_and_the_mouth(blender_report, character_dir):
    names = json.loads((character_dir / "result.json").read_text())["rig"]["names"]
    meshes = blender_report["glb"]
    skin = next(m for m in meshes if m["faces"] > 1000 and "jawOpen" in m["shape_keys"])
    assert set(names) <= set(skin["shape_keys"])
    # The jaw drops by millimetres, and what moves most is the lower face (Blender is Z up).
    assert skin["jaw_open_max_m"] > 0.003
    low, high = skin["z_range"]
    assert skin["jaw_open_moved_centroid_z"] < low + 0.5 * (high - low)
    hair = [m for m in meshes if m["faces"] == 0 and m["edges"] > 0]
    assert hair and set(names) <= set(hair[0]["shape_keys"])
    # the head's eyes, teeth and tongue arrive as objects of their own, driven by the same names
    head = json.loads((character_dir / "result.json").read_text())["head"]
    assert skin["vertices"] == head["skin_vertices"]
    for part in ("eye_left", "eye_right", "teeth_upper", "teeth_lower", "tongue"):
        found = [m for m in meshes if m["name"].startswith(part)]
        assert found and found[0]["vertices"] == head["parts"][part] and set(names) <= set(found[0]["shape_keys"]), part


def test_usd_shape_keys_and_curves(blender_report, character):
    # Blender's USD importer drops a blendshape with no offsets at all (tongueOut on a face without
    # a tongue); every shape that moves something must arrive.
    import numpy as np

    head = character.head
    names = [n for k, n in enumerate(head.template.names) if np.abs(head.deltas[k]).max() > 0]
    objects = blender_report["usd"]
    # one mesh: skin, eyes, teeth and tongue in the template's vertex order, every shape on it
    whole = [o for o in objects if o["type"] == "MESH" and o["vertices"] == len(head.wrap.mesh.vertices)]
    assert whole and set(names) <= set(whole[0]["shape_keys"])
    assert any(o["type"] == "CURVES" or o["type"] == "CURVE" for o in objects)
