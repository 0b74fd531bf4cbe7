"""Batches through the real pipeline: bad photos, kill -9 then --resume, Dask/Ray == local.

Photos are the shared CC0 portraits downscaled to 240 px in a temporary folder and meshed at
stride 2 (the rig's cost follows the vertex count), to keep the file near a minute on two cores.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shared_data import PHOTOS, shared

from lifelike.batch import EXIT_SOME_FAILED, MANIFEST, read_manifest, run_batch
from lifelike.pipeline import ReconstructOptions

SIZE = 240
OPTIONS = ReconstructOptions(stride=2)
GOOD = ("071", "016")


def _small(source: Path, target: Path, flip: bool = False) -> Path:
    image = Image.open(source).convert("RGB").resize((SIZE, SIZE), Image.LANCZOS)
    if flip:
        image = image.transpose(Image.FLIP_LEFT_RIGHT)
    image.save(target, quality=92)
    return target


@pytest.fixture(scope="module")
def photos(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("photos")
    for name in GOOD:
        _small(shared(PHOTOS / f"{name}.jpg"), folder / f"{name}.jpg")
    whole = (folder / "071.jpg").read_bytes()
    (folder / "corrupt.jpg").write_bytes(whole[: len(whole) // 3])  # a truncated download
    (folder / "empty.png").write_bytes(b"")
    ramp = np.linspace(0, 255, SIZE, dtype=np.uint8)
    Image.fromarray(np.dstack([np.tile(ramp, (SIZE, 1))] * 3)).save(folder / "wall.png")  # no face
    return folder


class _KillAWorker:
    """Progress callback that SIGKILLs the loky worker running a good photo (as the OOM killer would)."""

    def __init__(self, out: Path):
        self.out = out
        self.killed: list[str] = []

    def __call__(self, state) -> None:
        import psutil

        deadline = time.monotonic() + 20
        while not self.killed and state.done >= 1 and time.monotonic() < deadline:
            for marker in self.out.glob(".*.run-*"):
                name, pid = marker.name[1:].rsplit(".run-", 1)[0], int(marker.name.rsplit("-", 1)[1])
                if name.startswith(GOOD) and pid != os.getpid():
                    psutil.Process(pid).kill()
                    self.killed.append(name)
                    return
            time.sleep(0.05)


@pytest.fixture(scope="module")
def local_batch(photos, tmp_path_factory):
    """2 good and 3 bad photos on 2 local workers; one worker is killed mid-photo on the way."""
    out = tmp_path_factory.mktemp("local") / "out"
    killer = _KillAWorker(out)
    report = run_batch([photos], out, OPTIONS, workers=2, progress=killer)
    return out, report, killer.killed


def _staging(out: Path) -> list[str]:
    return [p.name for p in out.iterdir() if p.name.startswith(".") and (".tmp-" in p.name or ".old-" in p.name)]


def test_bad_photos_are_recorded_and_the_good_ones_finish(local_batch, photos):
    out, report, _ = local_batch
    assert report.total == 5 and report.ok == 2 and report.failed == 3
    assert report.exit_code == EXIT_SOME_FAILED
    records = read_manifest(out / MANIFEST)
    by_input = {Path(r["input"]).name: r for r in records.values()}
    assert set(by_input) == {"071.jpg", "016.jpg", "corrupt.jpg", "empty.png", "wall.png"}
    assert by_input["corrupt.jpg"]["error_type"] == "ImageDecodeError" and by_input["corrupt.jpg"]["exit_code"] == 4
    assert by_input["empty.png"]["error_type"] == "InputFileError"
    assert by_input["wall.png"]["error_type"] == "NoFaceError" and by_input["wall.png"]["exit_code"] == 6
    for name in GOOD:
        record = by_input[f"{name}.jpg"]
        assert record["status"] == "ok" and record["error"] is None and record["seconds"] > 0
        import hashlib

        assert record["sha256"] == hashlib.sha256((photos / f"{name}.jpg").read_bytes()).hexdigest()
        for rel in record["outputs"].values():
            assert (out / rel).is_file() and (out / rel).stat().st_size > 0
        result = json.loads((out / record["outputs"]["result"]).read_text())
        assert result["input"]["width"] == SIZE and result["mesh"]["stride_px"] == 2 and result["mesh"]["vertices"] > 1000
    for record in records.values():
        if record["status"] != "ok":
            assert record["outputs"] == {} and not (out / record["name"]).exists()
    assert _staging(out) == []
    assert len((out / MANIFEST).read_text().splitlines()) == 5  # one line per photo


def test_a_worker_killed_mid_photo_is_rerun_and_the_batch_goes_on(local_batch):
    out, report, killed = local_batch
    assert len(killed) == 1, "no worker was running a good photo after the first one finished"
    assert killed[0] in {s.name for s in report.summaries if s.status == "ok"}
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no markers, no staging


def _without_timings(value):
    """result.json minus its timing fields: every key named ``seconds``, at any depth."""
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _comparable(folder: Path) -> tuple[dict, bytes]:
    result = json.loads((folder / "result.json").read_text())
    assert "seconds" in result
    return _without_timings(result), (folder / "character.glb").read_bytes()


def _assert_same_outputs(out_a: Path, out_b: Path, names: list[str]) -> None:
    for name in names:
        result_a, glb_a = _comparable(out_a / name)
        result_b, glb_b = _comparable(out_b / name)
        assert result_a == result_b, (name, _differences(result_a, result_b))
        assert glb_a == glb_b, name


def _differences(a, b, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for key in sorted(set(a) | set(b)) for d in _differences(a.get(key), b.get(key), f"{path}.{key}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{path}[{i}]")][:5]
    return [] if a == b else [f"{path}: {str(a)[:60]} != {str(b)[:60]}"]


def _good_names(out: Path) -> list[str]:
    return sorted(name for name, r in read_manifest(out / MANIFEST).items() if r["status"] == "ok")


@pytest.mark.parametrize("backend", ["dask", "ray"])
def test_cluster_backends_give_the_same_bytes_as_local(backend, local_batch, photos, tmp_path):
    module = {"dask": "distributed", "ray": "ray"}[backend]
    if importlib.util.find_spec(module) is None:
        message = f"{module} is not installed (pip install 'lifelike[{backend}]')"
        if os.environ.get("CI") == "true":
            pytest.fail(f"{message}: CI installs the test extras, so the {backend} back-end must be tested")
        pytest.skip(message)
    out_local, _, _ = local_batch
    names = _good_names(out_local)
    inputs = [photos / f"{name}.jpg" for name in GOOD]
    environment = dict(os.environ)
    report = run_batch(inputs, tmp_path / "out", OPTIONS, workers=2, backend=backend)
    assert report.ok == len(inputs) and report.failed == 0 and report.backend == backend
    # a local Dask cluster's nannies write Dask's worker settings (MALLOC_TRIM_THRESHOLD_, ...)
    # into this process's environment; whatever it starts next must not inherit them
    assert dict(os.environ) == environment
    assert sorted(s.name for s in report.summaries) == names
    _assert_same_outputs(out_local, tmp_path / "out", names)


def test_kill_9_mid_run_then_resume_does_every_photo_exactly_once(photos, tmp_path):
    import psutil

    folder = tmp_path / "in"
    folder.mkdir()
    for name in GOOD:
        os.link(photos / f"{name}.jpg", folder / f"{name}.jpg")
        _small(photos / f"{name}.jpg", folder / f"{name}-flipped.jpg", flip=True)
    out = tmp_path / "out"
    manifest = out / MANIFEST
    command = [sys.executable, "-m", "lifelike.cli", "batch", str(folder), "-o", str(out), "--workers", "2", "--stride", "2", "--json"]
    driver = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (manifest.exists() and manifest.read_bytes().count(b"\n") >= 1):
            assert driver.poll() is None, "the batch ended before it could be killed"
            time.sleep(0.05)
        workers = psutil.Process(driver.pid).children(recursive=True)
        os.kill(driver.pid, signal.SIGKILL)  # the driver only: its workers must notice and stop
        driver.wait(10)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    before = read_manifest(manifest)
    assert 1 <= len(before) < 4, "the kill should land mid-run"
    lines = [json.loads(line) for line in driver.stdout.read().decode().splitlines()]
    assert lines[0]["event"] == "start" and all(line["event"] == "photo" for line in lines[1:])
    psutil.wait_procs(workers, timeout=10)
    assert not any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers), "orphaned workers"

    report = run_batch([folder], out, OPTIONS, workers=2, resume=True)
    assert report.skipped == len(before) and report.ok == 4 - len(before) and report.failed == 0
    lines = [json.loads(line) for line in manifest.read_text().splitlines()]
    names = [line["name"] for line in lines]
    assert len(names) == 4 and len(set(names)) == 4  # every photo exactly once
    assert all(line["status"] == "ok" for line in lines)
    assert _staging(out) == []
    assert sorted(p.name for p in out.iterdir()) == sorted(names + [MANIFEST])
    again = run_batch([folder], out, OPTIONS, workers=2, resume=True)
    assert again.skipped == 4 and again.summaries == ()
    # a changed photo is redone on resume, the others are not
    _small(photos / "016.jpg", folder / "071-flipped.jpg")
    third = run_batch([folder], out, OPTIONS, workers=1, resume=True)
    assert [Path(s.input).name for s in third.summaries] == ["071-flipped.jpg"]
