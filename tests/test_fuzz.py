"""Replay the fuzz corpus through every loader, and fuzz a fixed number of inputs when atheris is there.

Every file in ``tests/data/fuzz-corpus`` (seed inputs and every crash the fuzzer ever found) must
end in our own error type or in success. Under CI the fuzzer itself runs for
``LIFELIKE_FUZZ_RUNS`` inputs (default 40,000 under CI; 0 disables) from a fixed seed.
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


# The CI run is a fixed, reproducible walk: libFuzzer's mutations follow ``-seed`` and atheris's
# coverage feedback is deterministic once Python's hash seed is fixed and the corpus is not
# reloaded on a timer (-reload=0), so the same commit explores the
# same inputs on every machine (a time budget would explore a machine-dependent amount, and a CI run
# could fail on a commit that passed here). Open-ended fuzzing with fresh seeds is ``make fuzz``.
FUZZ_SEED = 20261213


def test_fuzz_for_a_bounded_number_of_inputs(tmp_path):
    runs = int(os.environ.get("LIFELIKE_FUZZ_RUNS", "40000" if os.environ.get("CI") == "true" else "0"))
    if runs <= 0:
        pytest.skip("fuzzing runs under CI (set LIFELIKE_FUZZ_RUNS to run it here)")
    if importlib.util.find_spec("atheris") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("atheris is not installed (make test installs lifelike[fuzz])")
        pytest.skip("atheris not installed: pip install -e '.[fuzz]'")
    work = tmp_path / "corpus"
    work.mkdir()
    for path in CORPUS.glob("*"):
        (work / path.name).write_bytes(path.read_bytes())
    env = dict(os.environ, PYTHONHASHSEED="0")
    done = subprocess.run(
        [sys.executable, str(HARNESS), f"-runs={runs}", f"-seed={FUZZ_SEED}", "-reload=0", "-max_total_time=300",
         "-rss_limit_mb=3072", "-timeout=20", f"-artifact_prefix={tmp_path}/", str(work)],
        capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    crashes = sorted(tmp_path.glob("crash-*")) + sorted(tmp_path.glob("timeout-*")) + sorted(tmp_path.glob("oom-*"))
    assert done.returncode == 0 and not crashes, _explain(crashes, done.stderr)


def _explain(crashes: list[Path], stderr: str) -> str:
    """The crash inputs (hex, to add to the corpus) and the Python traceback of replaying the first."""
    lines = [f"{path.name}: {path.read_bytes()[:4096].hex()}" for path in crashes]
    if crashes:
        import traceback

        try:
            _run_one()(crashes[0].read_bytes())
        except BaseException:  # the very thing the fuzzer caught: show where it comes from
            lines.append(traceback.format_exc()[-3000:])
    return "\n".join(lines + [stderr[-2000:]])
