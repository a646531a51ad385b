"""Execution backends of the benchmark harness: run a picklable task function over tasks in this
process, on a local spawn process pool, or as Ray core tasks, yielding results as they finish."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

BACKENDS = ("local", "ray")
RAY_WAIT_BATCH = 64
"""Most finished Ray tasks the backend collects per ``ray.wait``."""

__all__ = ["BACKENDS", "local_backend", "ray_backend", "ray_init_kwargs", "worker_init"]


def worker_init() -> None:
    """Pool initializer: one thread per worker (the pool provides the parallelism)."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def local_backend(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int) -> Iterator[Any]:
    """``fn(task)`` for every task: in this process for ``workers`` <= 1, else on a spawn pool of
    ``workers`` processes (results in completion order)."""
    if workers <= 1:
        for task in tasks:
            yield fn(task)
        return
    # spawn, not fork: a forked torch (SB3 agents) can deadlock, and fresh workers match ray's.
    with mp.get_context("spawn").Pool(processes=workers, initializer=worker_init) as pool:
        yield from pool.imap_unordered(fn, tasks)


def ray_init_kwargs(workers: int, environ: Mapping[str, str] = os.environ) -> dict[str, Any]:
    """Arguments of ``ray.init`` for the ``ray`` backend: join the running cluster that
    ``RAY_ADDRESS`` names (``auto``, ``ray://host:10001``, ``host:6379``; its own CPUs set the
    parallelism, and Ray refuses ``num_cpus`` there), else start a local Ray with ``workers`` CPUs
    (also for ``RAY_ADDRESS=local``)."""
    address = environ.get("RAY_ADDRESS", "").strip()
    if address and address != "local":
        return {"address": address, "log_to_driver": False}
    return {"num_cpus": workers, "include_dashboard": False, "log_to_driver": False}


def ray_backend(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int) -> Iterator[Any]:
    """``fn(task)`` for every task as Ray core tasks of one CPU each (results in completion order;
    closing the generator cancels the tasks still pending)."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("the 'ray' backend needs Ray: `pip install -e '.[ray]'` (or use --backend local)") from exc
    if not ray.is_initialized():
        in_main = threading.current_thread() is threading.main_thread()
        sigterm = signal.getsignal(signal.SIGTERM) if in_main else None
        ray.init(**ray_init_kwargs(workers))
        if sigterm is not None:  # ray.init installs its own SIGTERM handler (sys.exit); keep the caller's
            signal.signal(signal.SIGTERM, sigterm)  # (None: not in the main thread, or a handler set outside Python)
    remote_task = ray.remote(num_cpus=1)(fn)
    pending = [remote_task.remote(task) for task in tasks]
    try:
        while pending:  # up to RAY_WAIT_BATCH results per wait: one wait per result is O(tasks^2)
            done, pending = ray.wait(pending, num_returns=min(len(pending), RAY_WAIT_BATCH), timeout=1.0)
            yield from ray.get(done)
    finally:
        for ref in pending:  # interrupted: do not leave the cluster busy with this suite
            ray.cancel(ref)
