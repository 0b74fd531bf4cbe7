"""Batch: many photos -> one output folder each, on all cores or on a Dask / Ray cluster.

The thesis's first application is 3D face data in bulk (section 1.2.5). One pure per-photo job,
:func:`process_photo` (path + options -> the same output folder as ``lifelike reconstruct`` + a
small :class:`PhotoSummary`), runs through joblib: the local process pool (loky) by default, or
the ``dask`` (``distributed``) and ``ray`` joblib back-ends, which connect to a cluster by address
or start a local one. No scheduler of our own.

Never losing or duplicating work rests on three things:

* each photo's folder is staged in a hidden sibling and renamed into place when complete
  (:func:`lifelike.outputs.write_outputs`), so ``OUTDIR/<name>/`` is whole or absent;
* ``OUTDIR/manifest.jsonl`` gets one line per finished photo, written only by the driver as one
  ``O_APPEND`` write followed by ``fsync``; a line torn by a kill is skipped by the reader and
  closed with a newline before the next run appends;
* ``resume`` skips a photo only if its last manifest line is ``ok``, its input's sha256 is
  unchanged and its folder is complete; stale staging folders are removed first. A lock on the
  manifest keeps two batches out of one OUTDIR.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import threading
import time
import unicodedata
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

from lifelike.errors import InputFileError, LifelikeError, MissingDependencyError, UsageError
from lifelike.pipeline import ReconstructOptions

__all__ = [
    "IMAGE_SUFFIXES", "LIST_SUFFIXES", "BACKENDS", "MANIFEST", "MANIFEST_SCHEMA", "EXIT_SOME_FAILED",
    "BatchJob", "Driver", "PhotoSummary", "BatchProgress", "BatchReport", "discover_inputs", "output_name",
    "plan_jobs", "file_sha256", "process_photo", "append_manifest", "read_manifest",
    "outputs_complete", "remove_stale_staging", "run_batch",
]

logger = logging.getLogger(__name__)

#: Files taken from folders (case-insensitive); a file named explicitly is tried whatever its type.
IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".jpe", ".jfif", ".png", ".tif", ".tiff", ".webp", ".bmp", ".gif", ".mpo"})
#: A file with one of these suffixes is a list of inputs, one per line.
LIST_SUFFIXES = frozenset({".txt", ".lst", ".list"})
BACKENDS = ("local", "dask", "ray")
MANIFEST = "manifest.jsonl"
MANIFEST_SCHEMA = "lifelike.batch/1"
#: Exit code of a batch that finished but where at least one photo failed (see the manifest).
EXIT_SOME_FAILED = 13
_STAGING = re.compile(r"^\..+\.(tmp|old|run)-[^/]+$")  # write_outputs' staging / swap folders, job markers
_NAME_HASH = 10  # hex digits of sha1(resolved path) in a folder name: 40 bits


@dataclass(frozen=True)
class BatchJob:
    """One photo to do: ``source`` (absolute path) -> ``OUTDIR/name/``."""

    source: Path
    name: str


@dataclass(frozen=True)
class PhotoSummary:
    """What one photo's job did: one manifest line.

    Attributes
    ----------
    input : str                 absolute path of the photo.
    name : str                  its folder under OUTDIR.
    sha256 : str or None        hex digest of the file's bytes (None if unreadable).
    status : str                ``"ok"`` or ``"failed"``.
    error : str or None         the one-line message of a failure.
    error_type : str or None    the error class (``NoFaceError``, ...).
    exit_code : int             what ``lifelike reconstruct`` would exit with (0 when ok).
    seconds : float             wall time of the job on its worker.
    outputs : dict[str, str]    role -> path relative to OUTDIR (empty when failed).
    warnings : list[str]
    worker : str                ``host:pid`` that ran it.
    """

    input: str
    name: str
    sha256: str | None
    status: str
    error: str | None
    error_type: str | None
    exit_code: int
    seconds: float
    outputs: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    worker: str = ""

    def record(self) -> dict:
        """The manifest line's JSON object."""
        finished = datetime.now(timezone.utc).isoformat(timespec="seconds")
        return {"schema": MANIFEST_SCHEMA, **asdict(self), "finished": finished}


@dataclass(frozen=True)
class BatchProgress:
    """Counts after each finished photo (what the progress bar shows)."""

    total: int
    done: int
    failed: int
    skipped: int
    elapsed: float
    last: PhotoSummary | None = None

    @property
    def rate(self) -> float:
        """Photos finished per minute in this run (skipped ones not counted)."""
        return 60.0 * self.done / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def eta(self) -> float | None:
        """Seconds left at the current rate (None before the first photo)."""
        left = self.total - self.skipped - self.done
        return 60.0 * left / self.rate if self.rate > 0 else None


@dataclass(frozen=True)
class BatchReport:
    """The end of a batch: counts, timings and every summary of this run."""

    total: int
    skipped: int
    summaries: tuple
    workers: int
    backend: str
    startup_seconds: float
    wall_seconds: float

    @property
    def failed(self) -> int:
        return sum(s.status != "ok" for s in self.summaries)

    @property
    def ok(self) -> int:
        return len(self.summaries) - self.failed

    @property
    def exit_code(self) -> int:
        """0 when every photo is done, :data:`EXIT_SOME_FAILED` when any failed."""
        return EXIT_SOME_FAILED if self.failed else 0


# ---------------------------------------------------------------- inputs and names


def discover_inputs(inputs: Sequence[str | os.PathLike], *, exclude: str | os.PathLike | None = None) -> list[Path]:
    """Expand files, folders (recursive, image types only) and lists of paths into photos.

    Parameters
    ----------
    inputs : sequence of path-like
        A file is a photo, unless its suffix is in :data:`LIST_SUFFIXES`: then each non-blank
        line not starting with ``#`` is a photo or folder, relative to the list's own folder.
        Folders are walked recursively in sorted order, skipping hidden entries and ``exclude``.
    exclude : path-like, optional
        A folder never walked into (the batch's OUTDIR, whose pictures are images too).

    Returns
    -------
    list of Path
        Absolute, resolved, each once, in the order given. Missing entries of a list are kept
        (their job fails and is recorded); a missing command-line input raises.

    Raises
    ------
    InputFileError
        A command-line input does not exist, or a list cannot be read.
    """
    skip = Path(exclude).resolve() if exclude is not None else None
    found: dict[Path, None] = {}
    for item in inputs:
        path = Path(item)
        if not path.exists():
            raise InputFileError(f"{path}: no such file or folder; check the path")
        if path.is_file() and path.suffix.lower() in LIST_SUFFIXES:
            for entry in _read_list(path):
                if entry.is_dir():
                    found.update(dict.fromkeys(_walk(entry, skip)))
                else:
                    found[entry.resolve()] = None
        elif path.is_dir():
            found.update(dict.fromkeys(_walk(path, skip)))
        else:
            found[path.resolve()] = None
    return list(found)


def _read_list(path: Path) -> list[Path]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the list of photos ({exc}); give a UTF-8 text file, one path a line") from None
    entries = [line.strip() for line in lines]
    return [path.parent / entry for entry in entries if entry and not entry.startswith("#")]


def _walk(folder: Path, skip: Path | None) -> Iterator[Path]:
    for root, dirs, files in os.walk(folder.resolve(), followlinks=False):
        here = Path(root)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and (skip is None or (here / d).resolve() != skip))
        for name in sorted(files):
            if not name.startswith(".") and Path(name).suffix.lower() in IMAGE_SUFFIXES:
                yield (here / name).resolve()


def output_name(path: str | os.PathLike) -> str:
    """A stable, unique folder name for a photo: ``<safe stem>-<sha1 of the resolved path>``.

    The stem keeps letters and digits of any script (NFC), other characters become ``_``, so the
    name never holds a separator, ``..``, a leading dot or dash, and fits any file system's limit.
    """
    resolved = Path(path).resolve()
    stem = unicodedata.normalize("NFC", resolved.stem)
    stem = re.sub(r"[^\w-]+", "_", stem).strip("_-")[:48] or "photo"
    digest = hashlib.sha1(os.fsencode(str(resolved))).hexdigest()[:_NAME_HASH]
    return f"{stem}-{digest}"


def plan_jobs(photos: Iterable[Path]) -> list[BatchJob]:
    """One :class:`BatchJob` per photo; raises if two names collide (never in practice)."""
    jobs = [BatchJob(Path(p), output_name(p)) for p in photos]
    names = [job.name for job in jobs]
    if len(set(names)) != len(names):
        raise UsageError("two inputs map to the same output name; rename one of them")
    return jobs


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# ---------------------------------------------------------------- the per-photo job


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
    start = time.perf_counter()
    out = Path(output)
    common = dict(input=str(source), name=out.name, worker=f"{socket.gethostname()}:{os.getpid()}")
    digest = None
    marker = out.parent / f".{out.name}.run-{socket.gethostname()}-{os.getpid()}"
    try:
        marker.touch()  # left behind only if this worker dies: the driver then knows the suspect
    except OSError:
        marker = None
    try:
        with _one_thread():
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
        return PhotoSummary(sha256=digest, status="failed", error=message, error_type=type(error).__name__,
                            exit_code=code, seconds=round(time.perf_counter() - start, 4), **common)
    finally:
        if marker is not None:
            marker.unlink(missing_ok=True)
    outputs = {role: f"{out.name}/{rel}" for role, rel in result["files"].items()}
    outputs["result"] = f"{out.name}/result.json"
    return PhotoSummary(sha256=digest, status="ok", error=None, error_type=None, exit_code=0,
                        seconds=round(time.perf_counter() - start, 4), outputs=outputs,
                        warnings=list(result.get("warnings", [])), **common)


# ---------------------------------------------------------------- manifest and folders


def append_manifest(path: str | os.PathLike, record: dict) -> None:
    """Append one complete JSON line with a single ``O_APPEND`` write, then ``fsync``."""
    line = (json.dumps(record, ensure_ascii=False) + "\n").encode("utf-8")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            if written != len(line):  # only on a full disk; the reader skips the torn line
                raise OSError(28, "short write to the manifest (disk full?)")
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        from lifelike.io.atomic import output_error

        raise output_error(path, exc) from None


def read_manifest(path: str | os.PathLike) -> dict[str, dict]:
    """The last record of each output name; torn or garbled lines are skipped with a warning."""
    records: dict[str, dict] = {}
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return records
    for number, line in enumerate(data.split(b"\n"), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line.decode("utf-8"))
            records[record["name"]] = record
        except (ValueError, KeyError, TypeError):
            logger.warning("%s line %d is incomplete (a killed run?); that photo will be redone", path, number)
    return records


def _close_torn_line(path: Path) -> None:
    """End a torn last line (a kill mid-write) so the next append starts a line of its own."""
    try:
        with open(path, "rb") as handle:
            handle.seek(0, os.SEEK_END)
            if handle.tell() == 0:
                return
            handle.seek(-1, os.SEEK_END)
            torn = handle.read(1) != b"\n"
    except FileNotFoundError:
        return
    if torn:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, b"\n")
            os.fsync(fd)
        finally:
            os.close(fd)


def outputs_complete(outdir: str | os.PathLike, name: str) -> bool:
    """True if ``OUTDIR/name/result.json`` parses and every file it lists exists and is non-empty."""
    folder = Path(outdir) / name
    try:
        result = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        return all((folder / rel).is_file() and (folder / rel).stat().st_size > 0 for rel in result["files"].values())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def remove_stale_staging(outdir: str | os.PathLike) -> int:
    """Remove the hidden staging folders (``.<name>.tmp-*``, ``.<name>.old-*``) and job markers
    (``.<name>.run-*``) a killed run left; return how many."""
    removed = 0
    for entry in Path(outdir).iterdir():
        if _STAGING.match(entry.name):
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed += 1
    if removed:
        logger.info("removed %d unfinished staging folder(s) in %s", removed, outdir)
    return removed


@contextmanager
def _locked(manifest: Path) -> Iterator[None]:
    """Hold an exclusive lock on the manifest for the whole batch (released even by kill -9)."""
    fd = os.open(manifest, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UsageError(f"another lifelike batch is writing into {manifest.parent}; wait for it to finish or choose another -o") from None
        yield
    finally:
        os.close(fd)


# ---------------------------------------------------------------- back-ends and the driver


@contextmanager
def _backend(backend: str, workers: int | None, address: str | None) -> Iterator[int]:
    """Enter a joblib back-end; yield the number of parallel workers it runs."""
    from joblib import parallel_config

    if backend == "local":
        if address:
            raise UsageError("--address is for --backend dask or ray; the local back-end runs on this machine")
        n = workers or _cpu_count()
        with parallel_config(backend="loky", n_jobs=n, inner_max_num_threads=1):
            yield n
    elif backend == "dask":
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise MissingDependencyError("the dask back-end needs its extra: pip install 'lifelike[dask]'") from None
        cluster = None
        try:
            if address:
                client = Client(address, timeout="30s")
            else:
                cluster = LocalCluster(n_workers=workers or _cpu_count(), threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
                client = Client(cluster)
        except OSError as exc:
            raise LifelikeError(f"cannot reach the Dask scheduler at {address}: {exc}; check the address "
                                "(tcp://HOST:8786) and that `dask scheduler` is running") from None
        try:
            n = sum(client.ncores().values())
            with parallel_config(backend="dask", wait_for_workers_timeout=60):
                yield n
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    elif backend == "ray":
        try:
            import ray
            from joblib import register_parallel_backend
            from ray.util.joblib.ray_backend import RayBackend
        except ImportError:
            raise MissingDependencyError("the ray back-end needs its extra: pip install 'lifelike[ray]'") from None

        class _StreamingRayBackend(RayBackend):
            # joblib refuses generators for multiprocessing-style pools (the stdlib pool can
            # deadlock); Ray's actor pool streams results fine, and the driver must record each
            # photo as it finishes, not all at the end.
            supports_return_generator = True

        register_parallel_backend("lifelike-ray", _StreamingRayBackend)
        pool_log = logging.getLogger("ray.util.multiprocessing.pool")  # warns about joblib's 'context'
        pool_level = pool_log.level
        try:
            if address:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
            else:
                ray.init(address="local", num_cpus=workers or _cpu_count(), include_dashboard=False,
                         log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise LifelikeError(f"cannot reach the Ray cluster at {address}: {exc}; check the address "
                                "(HOST:6379, or ray://HOST:10001) and that `ray start --head` is running") from None
        try:
            n = workers or int(ray.cluster_resources().get("CPU", 1))
            pool_log.setLevel(logging.ERROR)
            with parallel_config(backend="lifelike-ray", n_jobs=n):
                yield n
        finally:
            pool_log.setLevel(pool_level)
            ray.shutdown()
    else:
        raise UsageError(f"unknown back-end {backend!r}; choose one of {', '.join(BACKENDS)}")


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _prepare_outdir(outdir: Path, *, resume: bool, force: bool) -> None:
    from lifelike.io.atomic import output_error
    from lifelike.outputs import prepare_output

    if (outdir / MANIFEST).is_file() and not (resume or force):
        raise UsageError(f"{outdir} holds an earlier batch; add --resume to finish it, or --force to redo every photo")
    prepare_output(outdir, force=resume or force)
    try:
        outdir.mkdir(exist_ok=True)
    except OSError as exc:
        raise output_error(outdir, exc) from None


def _already_done(job: BatchJob, record: dict | None, outdir: Path) -> bool:
    if record is None or record.get("status") != "ok" or not outputs_complete(outdir, job.name):
        return False
    try:
        return file_sha256(job.source) == record.get("sha256")
    except OSError:
        return False


class _Recorder:
    """The driver's side of each finished photo: the manifest line, then the progress callback."""

    def __init__(self, manifest: Path, total: int, skipped: int, ready: float, progress):
        self.manifest, self.total, self.skipped, self.ready, self.progress = manifest, total, skipped, ready, progress
        self.summaries: list[PhotoSummary] = []

    def __call__(self, summary: PhotoSummary) -> None:
        append_manifest(self.manifest, summary.record())
        self.summaries.append(summary)
        if self.progress is not None:
            failed = sum(s.status != "ok" for s in self.summaries)
            self.progress(BatchProgress(self.total, len(self.summaries), failed, self.skipped,
                                        time.perf_counter() - self.ready, summary))


_MAX_UNEXPLAINED = 3  # crashes in a row that no photo could be blamed for, before the batch stops


def _run_jobs(todo: list[BatchJob], outdir: Path, options: ReconstructOptions, n: int, record: _Recorder) -> None:
    """Run ``todo`` on the active joblib back-end, recording each photo as it finishes.

    When a worker dies (the OOM killer, a crash in native code), joblib abandons the whole round.
    The photos whose job markers are left are the suspects: each is rerun alone in a fresh
    worker, and one that kills its worker again is recorded as failed; the rest go on.
    """
    from joblib import Parallel, delayed

    driver = Driver.current()
    pending = {job.name: job for job in todo}
    unexplained = 0
    while pending:
        tasks = (delayed(process_photo)(str(job.source), str(outdir / job.name), options, driver) for job in list(pending.values()))
        try:
            for summary in Parallel(return_as="generator_unordered", batch_size=1)(tasks):
                record(summary)
                pending.pop(summary.name, None)
            return
        except LifelikeError:
            raise
        except Exception as exc:  # noqa: BLE001 - a worker died or the cluster failed
            reason = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
            suspects = sorted({m.name[1:].rsplit(".run-", 1)[0] for m in outdir.glob(".*.run-*")} & set(pending))
            remove_stale_staging(outdir)
            if n < 2 or unexplained >= _MAX_UNEXPLAINED:
                raise LifelikeError(f"the batch stopped: {reason}; the {len(record.summaries)} photo(s) finished are "
                                    "recorded, rerun with --resume to do the rest") from exc
            logger.warning("a worker died (%s); rerunning %d photo(s) one by one, then the rest", reason, len(suspects))
            blamed = 0
            for name in suspects:
                job = pending.pop(name)
                try:
                    # two jobs allowed, one given: joblib runs it in a worker, never in the driver
                    summary = Parallel(n_jobs=2)([delayed(process_photo)(str(job.source), str(outdir / name), options, driver)])[0]
                except LifelikeError:
                    raise
                except Exception:  # noqa: BLE001 - it killed its worker again
                    remove_stale_staging(outdir)
                    blamed += 1
                    summary = PhotoSummary(input=str(job.source), name=name, sha256=None, status="failed",
                                           error=f"{job.source}: the worker died while reconstructing this photo, twice "
                                                 "(out of memory, or a crash); try a smaller --max-pixels",
                                           error_type="WorkerDied", exit_code=1, seconds=0.0)
                record(summary)
            unexplained = 0 if blamed else unexplained + 1


def run_batch(
    inputs: Sequence[str | os.PathLike],
    outdir: str | os.PathLike,
    options: ReconstructOptions = ReconstructOptions(),
    *,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[BatchProgress], None] | None = None,
) -> BatchReport:
    """Reconstruct every photo of ``inputs`` into ``OUTDIR/<name>/``, in parallel, resumably.

    Parameters
    ----------
    inputs : sequence of path-like
        Photos, folders and lists of paths (:func:`discover_inputs`).
    outdir : path-like
        Created if missing. An earlier batch's folder needs ``resume`` or ``force``.
    options : ReconstructOptions
        The same for every photo.
    workers : int, optional
        Parallel jobs; default every core (local) or every worker of the cluster.
    backend : {"local", "dask", "ray"}
    address : str, optional
        Dask scheduler (``tcp://host:8786``) or Ray cluster address; without it a local cluster
        of ``workers`` processes is started and stopped.
    resume : bool
        Skip photos whose last manifest line is ok, whose sha256 is unchanged and whose folder
        is complete; redo the rest.
    force : bool
        Redo every photo, replacing its folder.
    progress : callable, optional
        Called with a :class:`BatchProgress` before the first job and after each photo.

    Returns
    -------
    BatchReport
        ``exit_code`` 0 if every photo is done, :data:`EXIT_SOME_FAILED` if any failed.

    Raises
    ------
    LifelikeError
        Before any photo: bad inputs or options, unwritable OUTDIR, missing back-end, an
        unreachable cluster, another batch in OUTDIR.
    KeyboardInterrupt
        Ctrl-C: finished photos stay recorded, unfinished staging folders are removed.
    """
    outdir = Path(outdir).resolve()
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be 1 or more, got {workers}")
    if backend not in BACKENDS:
        raise UsageError(f"unknown back-end {backend!r}; choose one of {', '.join(BACKENDS)}")
    jobs = plan_jobs(discover_inputs(inputs, exclude=outdir))
    if not jobs:
        raise UsageError("no photos found in the inputs; give image files (jpg, png, tif, webp...), folders or a .txt list")
    _prepare_outdir(outdir, resume=resume, force=force)
    manifest = outdir / MANIFEST
    with _locked(manifest):
        remove_stale_staging(outdir)
        _close_torn_line(manifest)
        records = read_manifest(manifest) if resume else {}
        todo = [job for job in jobs if not (resume and _already_done(job, records.get(job.name), outdir))]
        skipped = len(jobs) - len(todo)
        logger.info("%d photo(s): %d to do, %d already done", len(jobs), len(todo), skipped)
        start = time.perf_counter()
        summaries: list[PhotoSummary] = []
        if progress is not None:
            progress(BatchProgress(len(jobs), 0, 0, skipped, 0.0))
        n = 0
        try:
            if todo:
                with _backend(backend, workers, address) as n:
                    ready = time.perf_counter()
                    on_summary = _Recorder(manifest, len(jobs), skipped, ready, progress)
                    _run_jobs(todo, outdir, options, n, on_summary)
                    summaries = on_summary.summaries
            else:
                ready = start
        finally:
            remove_stale_staging(outdir)
    end = time.perf_counter()
    return BatchReport(total=len(jobs), skipped=skipped, summaries=tuple(summaries), workers=n, backend=backend,
                       startup_seconds=round(ready - start, 4), wall_seconds=round(end - start, 4))
