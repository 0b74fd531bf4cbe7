"""The pure per-photo job that every back-end runs, and what makes a killed batch's workers stop."""

from __future__ import annotations

import functools
import logging
import os
import socket
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from lifelike.batch.inputs import file_sha256
from lifelike.batch.manifest import PhotoSummary
from lifelike.errors import InputFileError, LifelikeError
from lifelike.pipeline import ReconstructOptions

__all__ = ["Driver", "process_photo"]

logger = logging.getLogger(__name__)


# glibc's mallopt parameters (malloc.h) and its own ceiling for the dynamic mmap threshold
# (HEAP_MAX_SIZE / 2 on 64-bit): arrays up to this size are served from the reused heap.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_HEAP_REUSE_BYTES = 32 * 1024 * 1024


@contextmanager
def _heap_reused() -> Iterator[None]:
    """Let glibc reuse freed memory during a photo, and hand it back to the system afterwards.

    Dask's nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` (so that idle workers
    return memory), and setting any malloc tunable switches off glibc's dynamic mmap threshold:
    every array over 128 KiB is then mmap'ed and unmapped again, its pages zero-filled on each
    first touch. Measured on 8 photos on 2 Dask workers: 3.1 M minor page faults against 0.21 M
    under loky, 8.3 s against 1.4 s of system time, 1.6x the CPU per photo. The job therefore
    raises the mmap threshold to glibc's own dynamic ceiling for its duration and trims the heap
    when it ends, which keeps Dask's intent (idle workers hold no freed memory). A no-op where the
    C library is not glibc.
    """
    libc = _glibc()
    if libc is not None:
        libc.mallopt(_M_MMAP_THRESHOLD, _HEAP_REUSE_BYTES)
        libc.mallopt(_M_TRIM_THRESHOLD, 2 * _HEAP_REUSE_BYTES)
    try:
        yield
    finally:
        if libc is not None:
            libc.malloc_trim(0)


@functools.lru_cache(maxsize=1)
def _glibc():
    """The C library through ctypes if it is glibc (looked up once: ``libc_ver`` reads the binary)."""
    import ctypes
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
        return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None
    except OSError:
        return None


@contextmanager
def _one_thread() -> Iterator[None]:
    """One thread per photo: the pool already uses every core.

    BLAS/OpenMP (threadpoolctl) and OpenCV get one thread, and joblib calls inside the pipeline
    run sequentially: in a Dask task joblib's nested default is the Dask back-end itself, which
    secedes the worker's thread and sent the hair fits of one photo across the cluster (measured:
    3 photos at a time on 2 single-thread workers).
    """
    import cv2
    from joblib import parallel_config
    from threadpoolctl import threadpool_limits

    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1), parallel_config(backend="sequential"):
            yield
    finally:
        cv2.setNumThreads(before)


@dataclass(frozen=True)
class Driver:
    """The process running a batch, as its workers can recognise it: host (+ boot time), pid, start."""

    host: str
    pid: int
    started: float

    @classmethod
    def current(cls) -> "Driver":
        import psutil

        me = psutil.Process()
        return cls(_host_key(), me.pid, round(me.create_time(), 2))

    def alive(self) -> bool:
        import psutil

        try:
            return abs(psutil.Process(self.pid).create_time() - self.started) < 0.05
        except psutil.Error:
            return False


def _host_key() -> str:
    import psutil

    return f"{socket.gethostname()}/{int(psutil.boot_time())}"


_WATCHED: set = set()


def _exit_with(driver: Driver | None) -> None:
    """A same-host worker exits once its driver is gone.

    ``kill -9`` of the driver leaves loky (and local Dask/Ray) workers alive, and they would go
    on with the photos already queued to them while a ``--resume`` redoes the same photos.
    """
    if driver is None or driver.pid == os.getpid() or driver.host != _host_key():
        return
    if not driver.alive():
        os._exit(70)
    if driver in _WATCHED:
        return
    _WATCHED.add(driver)

    def watch():
        while driver.alive():
            time.sleep(0.25)
        os._exit(70)  # staging folders it leaves are removed by the next run

    threading.Thread(target=watch, name="lifelike-batch-driver-watch", daemon=True).start()


def process_photo(source: str, output: str, options: ReconstructOptions = ReconstructOptions(),
                  driver: Driver | None = None) -> PhotoSummary:
    """Reconstruct one photo into ``output`` (as ``lifelike reconstruct --force`` would).

    Pure apart from the output folder it writes atomically: safe to run on any worker, twice.

    Parameters
    ----------
    source : str
        The photo's path (the worker must see the same file system).
    output : str
        Its output folder, ``OUTDIR/<name>``; replaced if present.
    options : ReconstructOptions
    driver : Driver, optional
        The batch's driver; a worker on its host exits when it dies (so a killed batch stops).

    Returns
    -------
    PhotoSummary
        ``status="failed"`` with the message for any failure of this photo (no face, corrupt
        file, or a bug: one bad photo never ends a batch); only Ctrl-C and kills propagate.
    """
    from lifelike.outputs import write_outputs
    from lifelike.pipeline import reconstruct

    _exit_with(driver)
    start, cpu = time.perf_counter(), time.process_time()
    out = Path(output)
    common = dict(input=str(source), name=out.name, worker=f"{socket.gethostname()}:{os.getpid()}")
    digest = None
    marker = out.parent / f".{out.name}.run-{socket.gethostname()}-{os.getpid()}"
    try:
        marker.touch()  # left behind only if this worker dies: the driver then knows the suspect
    except OSError:
        marker = None
    try:
        with _one_thread(), _heap_reused():
            try:
                digest = file_sha256(source)
            except OSError as exc:
                raise InputFileError(f"{source}: cannot read ({exc.strerror or exc}); check the path and permissions") from None
            character = reconstruct(source, options)
            result = write_outputs(character, out, force=True)
    except Exception as error:  # noqa: BLE001 - recorded, the batch goes on
        if not isinstance(error, LifelikeError):
            logger.exception("internal error on %s", source)
        code = error.exit_code if isinstance(error, LifelikeError) else 1
        message = str(error) if isinstance(error, LifelikeError) else f"internal error: {type(error).__name__}: {error}"
        parameters = list(error.parameters) if isinstance(error, LifelikeError) else []
        return PhotoSummary(sha256=digest, status="failed", error=message, error_type=type(error).__name__,
                            error_parameters=parameters, exit_code=code, seconds=round(time.perf_counter() - start, 4),
                            cpu_seconds=round(time.process_time() - cpu, 4), **common)
    finally:
        if marker is not None:
            marker.unlink(missing_ok=True)
    outputs = {role: f"{out.name}/{rel}" for role, rel in result["files"].items()}
    outputs["result"] = f"{out.name}/result.json"
    return PhotoSummary(sha256=digest, status="ok", error=None, error_type=None, exit_code=0,
                        seconds=round(time.perf_counter() - start, 4), cpu_seconds=round(time.process_time() - cpu, 4),
                        outputs=outputs,
                        warnings=list(result.get("warnings", [])), **common)
