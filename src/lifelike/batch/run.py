"""The batch driver: resume, run the jobs on a back-end, record each photo, survive dead workers."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from lifelike.batch.backends import BACKENDS, open_backend
from lifelike.batch.inputs import BatchJob, discover_inputs, file_sha256, plan_jobs
from lifelike.batch.job import Driver, process_photo
from lifelike.batch.manifest import (MANIFEST, PhotoSummary, _close_torn_line, _locked, append_manifest, outputs_complete,
                                     read_manifest, remove_stale_staging)
from lifelike.errors import LifelikeError, UsageError
from lifelike.pipeline import ReconstructOptions

__all__ = ["EXIT_SOME_FAILED", "BatchProgress", "BatchReport", "run_batch"]

logger = logging.getLogger(__name__)

#: Exit code of a batch that finished but where at least one photo failed (see the manifest).
EXIT_SOME_FAILED = 13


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


def _prepare_outdir(outdir: Path, *, resume: bool, force: bool) -> None:
    from lifelike.io.atomic import output_error
    from lifelike.outputs import prepare_output

    if (outdir / MANIFEST).is_file() and not (resume or force):
        raise UsageError(f"{outdir} holds an earlier batch; set resume to finish it, or force to redo every photo",
                         parameters=("resume", "force"))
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
                                    "recorded, rerun with resume to do the rest", parameters=("resume",)) from exc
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
                                                 "(out of memory, or a crash); try a smaller max_pixels",
                                           error_type="WorkerDied", error_parameters=["max_pixels"], exit_code=1, seconds=0.0)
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
        raise UsageError(f"workers must be 1 or more, got {workers}", parameters=("workers",))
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
        if progress is not None:
            progress(BatchProgress(len(jobs), 0, 0, skipped, 0.0))
        try:
            summaries, n, ready = _run_todo(todo, outdir, options, workers, backend, address,
                                            _Recorder(manifest, len(jobs), skipped, start, progress))
        finally:
            remove_stale_staging(outdir)
    end = time.perf_counter()
    return BatchReport(total=len(jobs), skipped=skipped, summaries=tuple(summaries), workers=n, backend=backend,
                       startup_seconds=round(ready - start, 4), wall_seconds=round(end - start, 4))


def _run_todo(todo, outdir, options, workers, backend, address, record: _Recorder):
    """Run ``todo`` on a back-end opened for it (none when nothing is to do): ``(summaries,
    workers, the time the back-end was ready)``; the recorder's clock starts then."""
    if not todo:
        return [], 0, record.ready
    with open_backend(backend, workers, address) as n:
        record.ready = time.perf_counter()
        _run_jobs(todo, outdir, options, n, record)
        return record.summaries, n, record.ready
