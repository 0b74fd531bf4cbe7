"""Per-stage limits stop a run with a LimitExceededError that names the stage and the limit."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from lifelike.errors import LimitExceededError
from lifelike.limits import guarded


def test_a_stage_past_its_time_limit_stops():
    start = time.perf_counter()
    with pytest.raises(LimitExceededError, match="tracing stage ran longer than its 0.3 s limit") as hit:
        with guarded("tracing", seconds=0.3):
            while True:
                np.linalg.svd(np.random.default_rng(0).random((60, 60)))
    assert "raise stage_timeout" in str(hit.value) and "--" not in str(hit.value)  # the library's own words
    assert hit.value.parameters == ("stage_timeout", "max_pixels", "preset")
    assert time.perf_counter() - start < 5


@pytest.mark.parametrize("sigint", ["handled", "ignored"])
def test_a_stage_past_its_memory_limit_stops(sigint):
    """Also in a process that ignores SIGINT (one started in the background, a test worker)."""
    import signal

    import psutil

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN if sigint == "ignored" else signal.default_int_handler)
    try:
        baseline = psutil.Process().memory_info().rss / 2 ** 20
        with pytest.raises(LimitExceededError, match="above its .* MB memory limit"):
            with guarded("hair", memory_mb=baseline + 200):
                blocks = []
                for _ in range(100):
                    blocks.append(np.ones(2 ** 24))  # 128 MB each
                    time.sleep(0.15)
        del blocks
    finally:
        signal.signal(signal.SIGINT, previous)


def test_the_time_limit_never_interrupts_an_import(tmp_path, monkeypatch):
    """An alarm inside a module's import waits for the import to finish, then stops the stage."""
    (tmp_path / "slow_module_for_limits.py").write_text("import time\ntime.sleep(0.4)\nDONE = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(LimitExceededError, match="rig stage ran longer than its 0.1 s limit"):
        with guarded("rig", seconds=0.1):
            import slow_module_for_limits  # noqa: F401
            while True:
                time.sleep(0.01)
    assert sys.modules["slow_module_for_limits"].DONE
    del sys.modules["slow_module_for_limits"]


def test_within_the_limits_nothing_happens():
    with guarded("detail", seconds=10, memory_mb=10 ** 6):
        value = sum(range(1000))
    assert value == 499500


def test_the_cli_reports_the_limit_it_hit(tmp_path, bearded_photo):
    done = subprocess.run([sys.executable, "-m", "lifelike.cli", "reconstruct", str(bearded_photo), "-o",
                           str(tmp_path / "out"), "--stage-timeout", "0.05"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 10, done.stderr
    assert done.stderr.startswith("error: the ") and "limit" in done.stderr and "Traceback" not in done.stderr
    assert "raise --stage-timeout" in done.stderr and "(--max-pixels) or --preset fast" in done.stderr
    assert not (tmp_path / "out").exists()
