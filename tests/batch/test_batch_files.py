"""Batch bookkeeping without the pipeline: input discovery, names, manifest, staging clean-up."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from lifelike.batch import (
    MANIFEST,
    append_manifest,
    discover_inputs,
    output_name,
    outputs_complete,
    plan_jobs,
    read_manifest,
    remove_stale_staging,
)
from lifelike.batch.manifest import _close_torn_line
from lifelike.errors import InputFileError, UsageError


def _touch(path: Path, data: bytes = b"x") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def test_folders_are_walked_recursively_for_images_only(tmp_path):
    a = _touch(tmp_path / "in" / "b.JPG")
    b = _touch(tmp_path / "in" / "sub" / "deeper" / "a.png")
    _touch(tmp_path / "in" / "notes.txt")
    _touch(tmp_path / "in" / "model.obj")
    _touch(tmp_path / "in" / ".hidden.jpg")
    _touch(tmp_path / "in" / ".cache" / "c.jpg")
    out = tmp_path / "in" / "out"
    _touch(out / "x-123" / "landmarks.png")  # the batch's own pictures are never inputs
    found = discover_inputs([tmp_path / "in"], exclude=out)
    assert found == [a.resolve(), b.resolve()]


def test_lists_are_relative_to_their_folder_and_duplicates_kept_once(tmp_path):
    a = _touch(tmp_path / "photos" / "a.jpg")
    b = _touch(tmp_path / "photos" / "b.webp")
    c = _touch(tmp_path / "more" / "c.tif")
    listing = tmp_path / "photos" / "list.txt"
    listing.write_text("# casting day 1\n\na.jpg\n  ../more  \nmissing.jpg\nb.webp\n", encoding="utf-8")
    found = discover_inputs([b, listing, a])
    # b first (given first), then the list in order; the missing entry is kept so its job fails.
    assert found == [b.resolve(), a.resolve(), c.resolve(), (tmp_path / "photos" / "missing.jpg").resolve()]


def test_an_explicit_file_is_a_photo_whatever_its_suffix(tmp_path):
    odd = _touch(tmp_path / "scan.bin")
    assert discover_inputs([odd]) == [odd.resolve()]


def test_missing_command_line_input_raises(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        discover_inputs([tmp_path / "nope"])


def test_unreadable_list_raises(tmp_path):
    listing = _touch(tmp_path / "l.txt", b"\xff\xfe\x00bad")
    with pytest.raises(InputFileError, match="UTF-8"):
        discover_inputs([listing])


@pytest.mark.parametrize("name", ["photo.jpg", "zoë café.JPG", "..jpg", "-rf.png", "名前 写真.png", "a/../b.jpg", "x" * 200 + ".jpg"])
def test_output_names_are_safe_and_stable(tmp_path, name):
    path = tmp_path / "in" / name
    _touch(path)
    out = output_name(path)
    assert out == output_name(path)  # stable
    assert out == output_name(str(path.resolve()))  # the same file whatever the spelling
    assert "/" not in out and "\\" not in out and not out.startswith((".", "-"))
    assert len(out.encode("utf-8")) < 200
    folder = (tmp_path / "OUT" / out).resolve()
    assert folder.parent == (tmp_path / "OUT").resolve()  # never escapes OUTDIR


def test_unicode_stems_survive_in_nfc(tmp_path):
    nfc = _touch(tmp_path / "caf\u00e9.jpg")
    nfd = _touch(tmp_path / "cafe\u0301.jpg")  # how macOS spells the same name
    assert output_name(nfc).startswith("caf\u00e9-")
    assert output_name(nfd).startswith("caf\u00e9-")
    assert output_name(nfc) != output_name(nfd)  # two files, two folders


def test_same_file_name_in_two_folders_gets_two_names(tmp_path):
    a = _touch(tmp_path / "day1" / "face.jpg")
    b = _touch(tmp_path / "day2" / "face.jpg")
    jobs = plan_jobs([a.resolve(), b.resolve()])
    assert jobs[0].name != jobs[1].name
    assert all(job.name.startswith("face-") for job in jobs)


def test_manifest_keeps_the_last_record_and_skips_a_torn_line(tmp_path):
    path = tmp_path / MANIFEST
    append_manifest(path, {"name": "a", "status": "failed"})
    append_manifest(path, {"name": "b", "status": "ok", "input": "/x/ünïcode b.jpg"})
    append_manifest(path, {"name": "a", "status": "ok"})
    with open(path, "ab") as handle:  # a kill in the middle of a write
        handle.write(b'{"name": "c", "status": "o')
    records = read_manifest(path)
    assert records == {"a": {"name": "a", "status": "ok"}, "b": {"name": "b", "status": "ok", "input": "/x/ünïcode b.jpg"}}
    # the next run closes the torn line, so its first append is a line of its own
    _close_torn_line(path)
    append_manifest(path, {"name": "c", "status": "ok"})
    assert read_manifest(path)["c"] == {"name": "c", "status": "ok"}
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and sum(1 for line in lines if line) == 5


def test_close_torn_line_leaves_a_whole_manifest_alone(tmp_path):
    path = tmp_path / MANIFEST
    append_manifest(path, {"name": "a"})
    before = path.read_bytes()
    _close_torn_line(path)
    _close_torn_line(tmp_path / "absent.jsonl")
    assert path.read_bytes() == before


def test_outputs_complete_needs_every_listed_file(tmp_path):
    folder = tmp_path / "p-1"
    _touch(folder / "character.glb", b"glTF")
    (folder / "result.json").write_text(json.dumps({"files": {"glb": "character.glb", "albedo": "maps/albedo.png"}}))
    assert not outputs_complete(tmp_path, "p-1")
    _touch(folder / "maps" / "albedo.png", b"")
    assert not outputs_complete(tmp_path, "p-1")  # empty file
    _touch(folder / "maps" / "albedo.png", b"png")
    assert outputs_complete(tmp_path, "p-1")
    (folder / "result.json").write_text('{"files": {"glb": "charac')  # torn
    assert not outputs_complete(tmp_path, "p-1")
    assert not outputs_complete(tmp_path, "absent")


def test_stale_staging_folders_are_removed_and_nothing_else(tmp_path):
    (tmp_path / ".a-1.tmp-x8k2").mkdir()
    _touch(tmp_path / ".b-2.old-4242" / "character.glb")
    keep = [tmp_path / "a-1", tmp_path / ".config"]
    for folder in keep:
        folder.mkdir()
    _touch(tmp_path / MANIFEST)
    assert remove_stale_staging(tmp_path) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([".config", "a-1", MANIFEST])


def test_plan_rejects_nothing_to_do_in_run_batch(tmp_path):
    from lifelike.batch import run_batch

    (tmp_path / "empty").mkdir()
    with pytest.raises(UsageError, match="no photos found"):
        run_batch([tmp_path / "empty"], tmp_path / "out")
    with pytest.raises(UsageError, match="^workers must be 1 or more") as refused:
        run_batch([tmp_path / "empty"], tmp_path / "out", workers=0)
    assert refused.value.parameters == ("workers",)
    with pytest.raises(UsageError, match="back-end"):
        run_batch([tmp_path / "empty"], tmp_path / "out", backend="slurm")


def test_an_earlier_batch_needs_resume_or_force(tmp_path):
    from lifelike.batch import run_batch

    photo = _touch(tmp_path / "a.jpg")
    out = tmp_path / "out"
    _touch(out / MANIFEST, b"")
    with pytest.raises(UsageError, match="set resume to finish it, or force") as refused:
        run_batch([photo], out)
    assert refused.value.parameters == ("resume", "force")
    os.remove(out / MANIFEST)
    _touch(out / "something")
    with pytest.raises(UsageError, match="not empty"):
        run_batch([photo], out)


_FAULTS_SCRIPT = """
import resource, sys, threading
import numpy as np
from lifelike.batch.job import _heap_reused

def faults(reuse):
    result = []
    def work():
        def allocate():
            for _ in range(100):
                np.ones(2 << 20, dtype=np.uint8)  # 2 MiB: over the default 128 KiB mmap threshold
        before = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
        if reuse:
            with _heap_reused():
                allocate()
        else:
            allocate()
        result.append(resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - before)
    thread = threading.Thread(target=work)  # Dask runs its tasks in a worker thread
    thread.start(); thread.join()
    return result[0]

print(faults(False), faults(True))
"""


def test_a_job_reuses_freed_memory_under_dasks_malloc_settings():
    """Dask's nanny sets MALLOC_TRIM_THRESHOLD_, which makes glibc mmap (and zero-fault) every
    large array anew; the job's allocator settings must bring the faults back to a warm heap's."""
    import platform
    import subprocess
    import sys

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        pytest.skip("the malloc tunables are glibc's")
    env = dict(os.environ, MALLOC_TRIM_THRESHOLD_="65536")
    out = subprocess.run([sys.executable, "-c", _FAULTS_SCRIPT], env=env, capture_output=True, text=True, check=True)
    plain, reused = map(int, out.stdout.split())
    assert plain > 100 * 400  # every 2 MiB array faulted its ~512 pages in again
    assert reused < plain / 20
