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
                import dask

                # the workers' 10 ms stack sampling cost 13 % more CPU per photo (measured, 8 photos)
                with dask.config.set({"distributed.worker.profile.enabled": False}):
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
