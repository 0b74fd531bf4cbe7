"""Replay the fuzz corpus through every loader, and fuzz for a bounded time when atheris is there.

Every file in ``tests/data/fuzz-corpus`` (seed inputs and every crash the fuzzer ever found) must
end in our own error type or in success. Under CI the fuzzer itself runs for
``LIFELIKE_FUZZ_SECONDS`` (default 60 s; 0 disables).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CORPUS = REPO / "tests" / "data" / "fuzz-corpus"
HARNESS = REPO / "fuzz" / "fuzz_loaders.py"


def _run_one():
    spec = importlib.util.spec_from_file_location("fuzz_loaders_replay", HARNESS)
    source = HARNESS.read_text().replace("import atheris\n", "").replace(
        "with atheris.instrument_imports():\n", "if True:\n")
    module = importlib.util.module_from_spec(spec)
    exec(compile(source, str(HARNESS), "exec"), module.__dict__)  # the harness without atheris
    return module.run_one


def test_corpus_replays_without_crashing():
    run_one = _run_one()
    inputs = sorted(CORPUS.glob("*"))
    assert len(inputs) >= 10, "the seed corpus is missing (python fuzz/make_seed_corpus.py)"
    for path in inputs:
        run_one(path.read_bytes())  # raises on anything but LifelikeError


def test_fuzz_for_a_bounded_time(tmp_path):
    seconds = int(os.environ.get("LIFELIKE_FUZZ_SECONDS", "60" if os.environ.get("CI") == "true" else "0"))
    if seconds <= 0:
        pytest.skip("fuzzing runs under CI (set LIFELIKE_FUZZ_SECONDS to run it here)")
    if importlib.util.find_spec("atheris") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("atheris is not installed (make test installs lifelike[fuzz])")
        pytest.skip("atheris not installed: pip install -e '.[fuzz]'")
    work = tmp_path / "corpus"
    work.mkdir()
    for path in CORPUS.glob("*"):
        (work / path.name).write_bytes(path.read_bytes())
    done = subprocess.run(
        [sys.executable, str(HARNESS), f"-max_total_time={seconds}", "-rss_limit_mb=3072", "-timeout=20",
         f"-artifact_prefix={tmp_path}/", str(work)],
        capture_output=True, text=True, timeout=seconds + 240, cwd=tmp_path)
    crashes = sorted(tmp_path.glob("crash-*")) + sorted(tmp_path.glob("timeout-*")) + sorted(tmp_path.glob("oom-*"))
    assert done.returncode == 0 and not crashes, (crashes, done.stderr[-3000:])
