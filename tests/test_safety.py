"""Safety and determinism: no network at run time, no pickles, and the same photo and
seed give the same bytes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "lifelike.cli"]

_BLOCK_SOCKETS = '''
import os, socket
_log = os.environ["LIFELIKE_NET_LOG"]
def _refuse(*args, **kwargs):
    with open(_log, "a") as fh:
        fh.write(repr(args)[:200] + "\\n")
    raise OSError("network access is blocked in this test")
socket.socket.connect = _refuse
socket.socket.connect_ex = _refuse
socket.create_connection = _refuse
socket.getaddrinfo = _refuse
'''


def _strip_timings(value):
    if isinstance(value, dict):
        return {k: _strip_timings(v) for k, v in value.items() if k not in ("seconds", "total_seconds")}
    if isinstance(value, list):
        return [_strip_timings(v) for v in value]
    return value


def test_whole_pipeline_runs_with_the_network_blocked(tmp_path, bearded_photo):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_BLOCK_SOCKETS)
    log = tmp_path / "net.log"
    env = dict(os.environ, PYTHONPATH=f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", LIFELIKE_NET_LOG=str(log))
    command = [*CLI, "reconstruct", str(bearded_photo), "-o", str(tmp_path / "out"), "-q"]
    if shutil.which("unshare") and subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0:
        command = ["unshare", "-n", *command]  # a network namespace with no interfaces at all
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert not log.exists(), log.read_text()  # nothing even tried to connect
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["rig"]["blendshapes"] >= 59 and result["hair"] is not None


def test_no_pickles_in_data_we_load():
    offenders = []
    for path in (REPO / "src" / "lifelike").rglob("*.py"):
        text = path.read_text()
        if "allow_pickle=True" in text or "import pickle" in text or "pickle.load" in text:
            offenders.append(str(path))
        for line in text.splitlines():
            if "np.load(" in line and "allow_pickle=False" not in line:
                offenders.append(f"{path}: {line.strip()}")
    assert not offenders, offenders


def test_same_photo_and_seed_give_the_same_bytes(tmp_path, bearded_photo, character_dir):
    out = tmp_path / "again"
    done = subprocess.run([*CLI, "reconstruct", str(bearded_photo), "-o", str(out), "-q", "--seed", "0"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    for name in ("character.glb", "character.usdz", "face.glb", "face.ply", "maps/normal.png", "maps/displacement.png",
                 "maps/head_color.png"):
        assert (out / name).read_bytes() == (character_dir / name).read_bytes(), name
    first = _strip_timings(json.loads((character_dir / "result.json").read_text()))
    second = _strip_timings(json.loads((out / "result.json").read_text()))
    first["input"].pop("path"), second["input"].pop("path")
    assert first == second
