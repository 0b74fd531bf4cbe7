"""The bad-input corpus (tests/data/bad/make_corpus.py): every case is a complete success or a
clean failure: its exit code, one line naming the problem and the fix, no traceback, and nothing
left in the output folder."""

from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
MAKE_CORPUS = REPO / "tests" / "data" / "bad" / "make_corpus.py"
LIGHT = ["--no-wrinkles", "--no-hair", "--no-expressions", "--quiet"]  # the stages a loader case needs


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, photo_paths) -> tuple[Path, list[dict]]:
    folder = tmp_path_factory.mktemp("bad")
    done = subprocess.run([sys.executable, str(MAKE_CORPUS), str(folder), "--face", str(photo_paths["071"])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return folder, json.loads((folder / "cases.json").read_text(encoding="utf-8"))


def _command(case: dict, folder: Path, out: Path) -> list[str]:
    path = folder / case["file"]
    cli = [sys.executable, "-m", "lifelike.cli"]
    command = case["command"]
    if command == "reconstruct":
        return cli + ["reconstruct", str(path), "-o", str(out), *LIGHT]
    if command == "template":
        return cli + ["reconstruct", str(folder / "upright.jpg"), "--template", str(path), "-o", str(out),
                      "--no-wrinkles", "--no-hair", "--quiet"]
    if command == "refine":
        return cli + ["refine", str(folder / "upright.jpg"), "--mesh", str(path), "-o", str(out), "--quiet"]
    if command == "transfer":
        return cli + ["transfer", "--target", str(path), "-o", str(out), "--quiet"]
    if command == "animate":
        return cli + ["animate", str(path), "--rig", str(folder / "upright.jpg"), "-o", str(out), "--quiet"]
    raise AssertionError(command)


def _limit_file_size(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_every_case(corpus, tmp_path):
    folder, cases = corpus
    failures = []
    for k, case in enumerate(cases):
        if case.get("same_mesh_as"):
            continue  # compared geometrically below
        out = Path(case.get("output") or tmp_path / f"out-{k}")
        limit = case.get("file_size_limit")
        done = subprocess.run(_command(case, folder, out), capture_output=True, text=True, timeout=600,
                              preexec_fn=_limit_file_size(limit) if limit else None)
        problems = []
        if case["expect"] == "ok":
            if done.returncode != 0:
                problems.append(f"exit {done.returncode}: {done.stderr.strip()[-300:]}")
            elif not (out / "result.json").is_file() or not (out / "character.glb").is_file():
                problems.append("incomplete result")
            elif case.get("warning"):
                warnings = json.loads((out / "result.json").read_text())["warnings"]
                if not any(case["warning"] in w for w in warnings):
                    problems.append(f"no warning {case['warning']!r} in result.json: {warnings}")
        else:
            lines = done.stderr.strip().splitlines()
            if done.returncode != case["expect"]:
                problems.append(f"exit {done.returncode}, expected {case['expect']}: {done.stderr.strip()[-300:]}")
            if "Traceback" in done.stderr or len(lines) != 1 or not lines[0].startswith("error: "):
                problems.append(f"not a one-line error: {done.stderr[-500:]!r}")
            if out.exists() and any(out.iterdir()):
                problems.append(f"left files in {out}")
        parent = out.parent if out.parent.exists() else None
        if parent is not None and parent != Path("/sys") and [p for p in parent.iterdir() if p.name.startswith(".")]:
            problems.append("left a hidden staging folder")
        if problems:
            failures.append((case["name"], problems))
    assert not failures, failures


def test_exif_rotations_give_the_upright_mesh(corpus):
    from lifelike.pipeline import ReconstructOptions, reconstruct

    folder, cases = corpus
    options = ReconstructOptions(wrinkles=False, hair=False, expressions=None, stride=4, head=False)
    upright = reconstruct(folder / "upright.png", options)
    worst = 0.0
    for case in cases:
        if not case.get("same_mesh_as"):
            continue
        rotated = reconstruct(folder / case["file"], options)
        assert rotated.photo.pixels.shape == upright.photo.pixels.shape, case["name"]
        assert np.array_equal(rotated.mesh.pixel, upright.mesh.pixel), case["name"]
        worst = max(worst, float(np.abs(rotated.mesh.vertices - upright.mesh.vertices).max()))
    assert worst < 0.5, worst
