"""The pipeline's worker thread: jobs in order, their warnings where the main thread takes them."""

from __future__ import annotations

import logging
import threading

import pytest

from lifelike.errors import UsageError
from lifelike.worker import WarningCollector, Worker


@pytest.fixture
def collector():
    logger = logging.getLogger("lifelike.test_worker")
    handler = WarningCollector()
    logger.addHandler(handler)
    yield handler
    logger.removeHandler(handler)


def test_a_jobs_warnings_land_where_its_result_is_taken(collector):
    log = logging.getLogger("lifelike.test_worker")
    worker = Worker(collector)
    try:
        future = worker.submit(log.warning, "from the job")
        future.result()  # the job has logged, on its thread, before the main thread does
        log.warning("from the main thread")
        assert collector.messages == ["from the main thread"]
        done = worker.take(future)
        assert collector.messages == ["from the main thread", "from the job"]
        assert done.warnings == ("from the job",) and done.seconds >= 0
        log.warning("after")  # the worker's hold ended with its job
        assert collector.messages[-1] == "after"
    finally:
        worker.close()


def test_jobs_run_in_order_on_one_thread_and_errors_reach_the_caller(collector):
    worker = Worker(collector)
    order, threads = [], set()
    gate = threading.Event()

    def job(name):
        gate.wait(5)
        order.append(name)
        threads.add(threading.get_ident())
        return name

    def fails():
        raise UsageError("bad input", parameters=("photo",))

    try:
        futures = [worker.submit(job, name) for name in ("first", "second", "third")]
        failing = worker.submit(fails)
        gate.set()
        assert [worker.take(f).value for f in futures] == ["first", "second", "third"]
        assert order == ["first", "second", "third"] and len(threads) == 1
        assert threading.get_ident() not in threads
        with pytest.raises(UsageError, match="bad input"):
            worker.take(failing)
    finally:
        worker.close()


_IMPORT_WATCH = r"""
import sys, threading
imported = []

class Watch:  # asked first for every module not yet imported
    def find_spec(self, name, path=None, target=None):
        if threading.current_thread() is not threading.main_thread():
            imported.append(name)
        return None

sys.meta_path.insert(0, Watch())
from lifelike.pipeline import reconstruct
character = reconstruct(sys.argv[1])
assert character.head is not None and character.hair is not None and character.rig is not None
# codecs are looked up by name, not imported by a package that another thread imports too
print("IMPORTED", sorted(n for n in set(imported) if not n.startswith("encodings.")))
"""


def test_the_worker_thread_imports_nothing_in_a_default_run(bearded_photo):
    """Two threads importing at once can meet in a package's circular imports (CPython gh-83065):
    every module the worker's jobs need is imported on the main thread before they start."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _IMPORT_WATCH, str(bearded_photo)], capture_output=True, text=True,
                         timeout=600, check=True)
    assert "IMPORTED []" in run.stdout.splitlines(), run.stdout[-2000:]
