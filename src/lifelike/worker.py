"""The pipeline's second thread and the warnings it keeps in order.

On two cores the stages that need each other's results run one after the other on the main
thread; a stage that needs none of the results still being made runs beside them on one worker
thread (:class:`Worker`). Its jobs are NumPy, SciPy and OpenCV work, which release the GIL.

Warnings end up in ``result.json`` in the order they were logged; a job's warnings are held back
and added where the main thread takes its result, so their order is the same on every run (and the
same as if the job had run on the main thread at that point).
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

__all__ = ["WarningCollector", "Worker", "Done"]


class WarningCollector(logging.Handler):
    """The messages of every warning logged while it is attached, in order; the worker's
    warnings wait in :meth:`hold`'s list until the main thread adds them."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []
        self._held: dict[int, list[str]] = {}

    def emit(self, record):
        self._held.get(threading.get_ident(), self.messages).append(record.getMessage())

    def hold(self) -> list[str]:
        """Hold this thread's warnings in the returned list from now on."""
        held: list[str] = []
        self._held[threading.get_ident()] = held
        return held

    def end_hold(self) -> None:
        # (not ``release``: logging.Handler's own lock methods are acquire / release)
        self._held.pop(threading.get_ident(), None)


@dataclass(frozen=True)
class Done:
    """A job's return value, its own wall seconds on the worker and the warnings it logged."""

    value: object
    seconds: float
    warnings: tuple[str, ...]


class Worker:
    """One thread beside the main one; jobs run in the order they were submitted."""

    def __init__(self, collector: WarningCollector):
        self._collector = collector
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lifelike-worker")

    def submit(self, fn, *args, **kwargs) -> Future:
        """Start ``fn(*args, **kwargs)``; the future's result is a :class:`Done`."""
        collector = self._collector

        def job() -> Done:
            held = collector.hold()
            try:
                start = time.perf_counter()
                value = fn(*args, **kwargs)
                return Done(value, round(time.perf_counter() - start, 4), tuple(held))
            finally:
                collector.end_hold()

        return self._pool.submit(job)

    def take(self, future: Future) -> Done:
        """Wait for a job (re-raising its error) and add its warnings to the collector's here."""
        done = future.result()
        self._collector.messages.extend(done.warnings)
        return done

    def close(self) -> None:
        # a failed stage does not wait for the worker's job (it ends on its own)
        self._pool.shutdown(wait=False, cancel_futures=True)
