"""The joblib back-ends of a batch: loky on this machine, a Dask or a Ray cluster (by address or local)."""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from typing import Iterator

from lifelike.errors import LifelikeError, MissingDependencyError, UsageError

__all__ = ["BACKENDS", "open_backend"]

BACKENDS = ("local", "dask", "ray")


@contextmanager
def open_backend(backend: str, workers: int | None, address: str | None) -> Iterator[int]:
    """Enter a joblib back-end; yield the number of parallel workers it runs.

    This process's environment is the same afterwards: Dask's nannies and ``ray.init`` both write
    into ``os.environ`` (see :func:`_environment_kept`).
    """
    with _environment_kept():
        with _backend(backend, workers, address) as n:
            yield n


@contextmanager
def _backend(backend: str, workers: int | None, address: str | None) -> Iterator[int]:
    from joblib import parallel_config

    if backend == "local":
        if address:
            raise UsageError("address is for backend dask or ray; the local back-end runs on this machine",
                             parameters=("address", "backend"))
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
                import dask

                # the workers' 10 ms stack sampling cost 13 % more CPU per photo (measured, 8 photos)
                with dask.config.set({"distributed.worker.profile.enabled": False}), _environment_kept():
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
                # Ray renices its workers to 15 (to keep its own daemons responsive); on a machine
                # that also runs other work the photos then got the leftovers: loky's and Dask's
                # workers run at the batch's own priority, so the local instance's do too
                ray.init(address="local", num_cpus=workers or _cpu_count(), include_dashboard=False,
                         log_to_driver=False, configure_logging=False, _system_config={"worker_niceness": 0})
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


@contextmanager
def _environment_kept() -> Iterator[None]:
    """Undo what a back-end writes into this process's environment.

    A local Dask cluster's nannies run in this process and ``os.environ.update`` Dask's
    ``pre-spawn-environ`` before spawning each worker, for good: ``MALLOC_TRIM_THRESHOLD_``,
    ``OMP_NUM_THREADS=1`` and the like then reach everything this process starts later (a Ray
    cluster started after a Dask one in the same benchmark inherited the malloc setting that
    cost 1.6x the CPU per photo, see ``job._heap_reused``), so the environment is restored as
    soon as the cluster is up. ``ray.init`` leaves ``PYTHONBREAKPOINT`` and a few ``RAY_*``
    variables behind; they are undone when the back-end closes.
    """
    saved = dict(os.environ)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
