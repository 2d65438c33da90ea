"""Executors that map a work unit over its calls: in process, a local process pool, or Ray.

Dataset job: ``pipeline.run_job`` hands each stage's units to one of ``EXECUTORS`` and records each result in
the manifest as it arrives, in whatever order the units finish (the bytes never depend on it).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from dataset_gen.job.layout import JobError

__all__ = ["EXECUTORS", "JobError", "death_report", "timed_call"]


def _init_worker() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    logging.basicConfig(level=logging.WARNING)


def timed_call(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``; a result dict (a unit's) gets the CPU seconds the call took in this process (all its threads;
    under Ray that includes the worker's own background threads, a small overcount) as ``cpu_s``, in place.

    A unit's ``timings`` are wall seconds: they grow when other processes share the cores (a job at idle priority
    waiting for one); its CPU time does not.
    """
    c0 = time.process_time()
    res = fn(*args)
    if isinstance(res, dict):
        res["cpu_s"] = time.process_time() - c0
    return res


def death_report(exits: Iterable[tuple[int, int | None]]) -> str:
    """What a broken process pool's workers died of, from their ``(pid, exitcode)``.

    Once one worker dies the pool SIGTERMs the others, and it may already have reaped the one that died first: the
    report names the workers that died of something else and only counts the ones the pool stopped.
    """
    exits = list(exits)
    dead = [f"pid {pid} {_describe_exit(code)}" for pid, code in exits if code not in (None, 0, -signal.SIGTERM)]
    stopped = sum(1 for _, code in exits if code == -signal.SIGTERM)
    parts = dead or ["exit status unknown"]
    if stopped:
        parts.append(f"the pool then stopped {stopped} other worker(s)")
    return "; ".join(parts)


def _describe_exit(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (killed, e.g. kill -9 or the out-of-memory killer)" if -code == signal.SIGKILL else ""
        return f"killed by {name}{hint}"
    return f"exit code {code}"


def _local_map(fn: Callable, calls: list[tuple], workers: int) -> Iterator[dict]:
    """Run ``fn(*args)`` for every call (:func:`timed_call`), in process (1 worker) or in a spawned process pool.

    Results come back in completion order. When a worker process dies (kill -9, out of memory), the results
    that finished before are yielded first and then a :class:`JobError` names the dead process.
    """
    if workers <= 1:
        for args in calls:
            yield timed_call(fn, *args)
        return
    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
    futures = [pool.submit(timed_call, fn, *args) for args in calls]
    yielded: set[int] = set()
    try:
        try:
            for fut in as_completed(futures):
                if fut.exception() is None:
                    yielded.add(id(fut))
                    yield fut.result()
                else:
                    fut.result()
        except BrokenProcessPool:
            processes = list(getattr(pool, "_processes", {}).values())
            dead = death_report([(p.pid, p.exitcode) for p in processes])
            finished = [f for f in futures if f.done() and not f.cancelled() and f.exception() is None
                        and id(f) not in yielded]
            for fut in finished:  # finished before the crash: keep them
                yield fut.result()
            lost = sum(1 for f in futures if not (f.done() and not f.cancelled() and f.exception() is None))
            raise JobError(f"a worker process died ({dead}); {lost} unit(s) "
                           "were not finished and are redone by --resume (finished units are kept)") from None
    except BaseException:
        # Ctrl-C / kill / a failed unit: stop at once. Finished units are already in the manifest; units in
        # flight are redone by --resume (their files are only ever replaced atomically).
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _ray_map(fn: Callable, calls: list[tuple], workers: int) -> Iterator[dict]:
    """Run ``fn(*args)`` for every call (:func:`timed_call`) as Ray tasks (one CPU each), results in completion order.

    Tasks are not retried: a crashed worker (kill -9, a lost node) stops the job with a :class:`JobError` after
    the results that finished before it, like the local pool; ``--resume`` redoes the rest.
    """
    try:
        import ray  # deferred: optional dependency (graspq[ray]), only for --backend ray
        from ray.exceptions import NodeDiedError, ObjectLostError, WorkerCrashedError  # deferred: as above
    except ImportError:
        raise JobError("--backend ray needs the optional dependency: pip install 'graspq[ray]'") from None
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(address=address) if address else ray.init(num_cpus=max(1, workers), include_dashboard=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(timed_call)
    pending = [remote.remote(fn, *args) for args in calls]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(done[0])
            except (WorkerCrashedError, NodeDiedError, ObjectLostError) as exc:
                first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                finished, pending = ray.wait(pending, num_returns=len(pending), timeout=0) if pending else ([], [])
                for ref in finished:  # finished before the crash: keep them
                    try:
                        yield ray.get(ref)
                    except Exception:  # noqa: BLE001 - only the first failure is reported
                        pending.append(ref)
                raise JobError(f"a Ray worker died ({type(exc).__name__}: {first_line}); {len(pending) + 1} unit(s) "
                               "were not finished and are redone by --resume (finished units are kept)") from None
            yield result
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


EXECUTORS: dict[str, Callable[[Callable, list[tuple], int], Iterable[dict]]] = {
    "local": _local_map,
    "ray": _ray_map,
}
