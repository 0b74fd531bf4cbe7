"""The wheel alone is the product: built from this checkout, installed into a clean virtualenv.

Installs with the exact versions of ``constraints.txt``: offline from a wheelhouse when one is
there (``$LIFELIKE_WHEELHOUSE``, default ``dist/wheelhouse`` from ``make wheelhouse``), else from
the package registry (pip's cache makes a second run fast). Then ``lifelike demo`` and
``lifelike view --check`` run there with nothing else on the path: no source checkout, no anny,
no node_modules.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from shared_data import missing

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
ASSETS = (REPO / "src" / "lifelike" / "data" / "anny" / "NOTICE", REPO / "src" / "lifelike" / "viewer" / "three" / "NOTICE")


def _run(command: list, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in command], capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    if not all(path.is_file() for path in ASSETS):
        missing("the wheel's data is not built: run `make assets` (tools/build_assets.py)")
    folder = tmp_path_factory.mktemp("dist")
    done = _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", folder, REPO], timeout=300)
    assert done.returncode == 0, done.stderr
    return next(folder.glob("lifelike-*.whl"))


def test_the_wheel_carries_its_data_and_their_notices(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "lifelike/data/anny/mpfb2/3dobjs/base.obj" in names and "lifelike/py.typed" in names
    assert sum(n.startswith("lifelike/data/anny/faceunits01/targets/faceunits/") for n in names) == 52
    assert {"lifelike/data/anny/NOTICE", "lifelike/data/anny/mpfb2/LICENSE.md",
            "lifelike/viewer/three/LICENSE", "lifelike/viewer/three/NOTICE",
            "lifelike/viewer/three/build/three.module.js", "lifelike/viewer/three/build/three.core.js"} <= names
    assert not any("anny/" in n and n.endswith(".py") for n in names)  # anny's data, never its code


def test_a_clean_virtualenv_with_the_wheel_runs_the_demo_and_the_viewer(wheel, tmp_path):
    venv = tmp_path / "venv"
    assert _run([sys.executable, "-m", "venv", venv], timeout=120).returncode == 0
    bin_dir = venv / "bin"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LIFELIKE_THREE_DIR", "VIRTUAL_ENV")}
    env.update(PATH=f"{bin_dir}{os.pathsep}{env.get('PATH', '')}", XDG_CACHE_HOME=str(tmp_path / "cache"))
    wheelhouse = Path(os.environ.get("LIFELIKE_WHEELHOUSE") or REPO / "dist" / "wheelhouse")
    offline = ["--no-index", "--find-links", wheelhouse] if wheelhouse.is_dir() else []
    done = _run([bin_dir / "python", "-m", "pip", "install", "--quiet", *offline,
                 "--constraint", REPO / "constraints.txt", wheel], env=env, cwd=tmp_path, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "ERROR" not in done.stderr, done.stderr[-2000:]  # no resolver complaint (anny's torch)
    assert _run([bin_dir / "python", "-m", "pip", "check"], env=env, timeout=120).returncode == 0

    done = _run([bin_dir / "lifelike", "demo", "-o", tmp_path / "demo"], env=env, cwd=tmp_path, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "demo" / "character.glb").stat().st_size > 100_000
    result = json.loads((tmp_path / "demo" / "result.json").read_text())
    assert result["rig"]["blendshapes"] >= 52  # the default template came out of the wheel
    assert f"{bin_dir / 'lifelike'} view" in done.stdout  # the real executable, whatever the venv

    done = _run([bin_dir / "lifelike", "view", tmp_path / "demo", "--check", "--json"], env=env, cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout)
    assert Path(summary["three_dir"]).is_relative_to(venv)  # the wheel's copy, not a node_modules
    assert "_three/build/three.core.js" in summary["fetched"]
