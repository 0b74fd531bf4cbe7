"""Per-stage guards: a stage that runs too long or grows too large stops with a clear error.

A photo can blow a stage up (hair tracing on a 24 MP dense beard, a huge mesh); unattended batch
runs must not hang or swap the machine to death. :func:`guarded` runs one stage under

* a wall-time limit (``SIGALRM``; only in the main thread, where signals are delivered), and
* a resident-memory limit (a watchdog thread polls the process's RSS with psutil and interrupts
  the main thread when it is exceeded, through a signal handler of its own: a process started in
  the background ignores SIGINT, where ``_thread.interrupt_main()`` does nothing).

Either raises :class:`~lifelike.errors.LimitExceededError` naming the stage, the limit and the
option that raises it.
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import threading

import psutil

from lifelike.errors import LimitExceededError

__all__ = ["guarded"]

_POLL_SECONDS = 0.1
#: When the alarm falls inside an import, it is tried again this much later.
_RETRY_SECONDS = 0.02
#: The signal whose handler the memory watchdog runs in the main thread.
_MEMORY_SIGNAL = getattr(signal, "SIGUSR2", signal.SIGINT)  # (Windows has no SIGUSR2)


class _MemoryExceeded(KeyboardInterrupt):
    """Raised in the main thread by the memory watchdog (a ``KeyboardInterrupt``, as Ctrl-C is: the
    stages' own ``except Exception`` clauses let it through)."""


def _importing(frame) -> bool:
    """Whether ``frame`` runs inside Python's import machinery (a module being executed)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


@contextlib.contextmanager
def guarded(stage: str, *, seconds: float | None = None, memory_mb: float | None = None):
    """Run the ``with`` body under a time and a memory limit (None = unlimited)."""
    in_main = threading.current_thread() is threading.main_thread()
    hit: dict[str, float] = {}
    previous_handler = None
    if seconds and in_main:
        def on_alarm(signum, frame):
            # An exception raised while a module executes can be printed and swallowed by the C
            # code that imported it (protobuf's upb, imported by mediapipe, does): the stage would
            # run on and stderr get a traceback. The limit is enforced just after the import.
            if _importing(frame):
                signal.setitimer(signal.ITIMER_REAL, _RETRY_SECONDS)
                return
            raise LimitExceededError(
                f"the {stage} stage ran longer than its {seconds:g} s limit; "
                "raise stage_timeout, or use a smaller photo (max_pixels) or preset fast",
                parameters=("stage_timeout", "max_pixels", "preset"))

        previous_handler = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
    stop = threading.Event()
    watchdog = previous_memory_handler = None
    if memory_mb and in_main:
        process = psutil.Process()

        def on_memory(signum, frame):
            raise _MemoryExceeded

        previous_memory_handler = signal.signal(_MEMORY_SIGNAL, on_memory)

        def watch():
            while not stop.wait(_POLL_SECONDS):
                rss = process.memory_info().rss / 2 ** 20
                if rss > memory_mb:
                    hit["rss"] = rss
                    _thread.interrupt_main(_MEMORY_SIGNAL)
                    return

        watchdog = threading.Thread(target=watch, name=f"lifelike-memory-{stage}", daemon=True)
        watchdog.start()
    try:
        yield
    except KeyboardInterrupt:
        if "rss" in hit:
            raise LimitExceededError(
                f"the {stage} stage used {hit['rss']:.0f} MB, above its {memory_mb:g} MB memory limit; "
                "raise memory_limit_mb, or use a smaller photo (max_pixels) or preset fast",
                parameters=("memory_limit_mb", "max_pixels", "preset")) from None
        raise
    finally:
        stop.set()
        if watchdog is not None:
            watchdog.join()
            signal.signal(_MEMORY_SIGNAL, previous_memory_handler or signal.SIG_DFL)
        if seconds and in_main:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous_handler or signal.SIG_DFL)
