"""Executors that map a work unit over its calls: in process, a local process pool, or Ray.

Dataset job: ``pipeline.run_job`` hands each stage's units to one of ``EXECUTORS`` and records each result in
the manifest as it arrives, in whatever order the units finish (the bytes never depend on it).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable

from dataset_gen.job.layout import JobError

__all__ = ["EXECUTORS", "JobError"]


def _init_worker() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    logging.basicConfig(level=logging.WARNING)


def _local_map(fn: Callable, calls: list[tuple], workers: int) -> Iterable[dict]:
    if workers <= 1:
        for args in calls:
            yield fn(*args)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
    futures = [pool.submit(fn, *args) for args in calls]
    try:
        for fut in as_completed(futures):
            yield fut.result()
    except BaseException:
        # Ctrl-C / kill / a failed unit: stop at once. Finished units are already in the manifest; units in
        # flight are redone by --resume (their files are only ever replaced atomically).
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _ray_map(fn: Callable, calls: list[tuple], workers: int) -> Iterable[dict]:
    try:
        import ray
    except ImportError:
        raise JobError("--backend ray needs the optional dependency: pip install 'graspq[ray]'") from None
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(address=address) if address else ray.init(num_cpus=max(1, workers), include_dashboard=False)
    remote = ray.remote(num_cpus=1)(fn)
    pending = [remote.remote(*args) for args in calls]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


EXECUTORS: dict[str, Callable[[Callable, list[tuple], int], Iterable[dict]]] = {
    "local": _local_map,
    "ray": _ray_map,
}
