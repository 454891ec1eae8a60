"""Engines that run per-sample tasks: in-process, a local process pool, or a Ray cluster.

Every engine runs the same pure task function on the same arguments; results come back in
completion order and the caller does not depend on that order (each task writes its own files).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from cornersim.errors import CornersimError

ENGINES = ("local", "ray")


def run_local(fn: Callable[..., Any], args: Iterable[tuple], workers: int) -> Iterator[Any]:
    """Run ``fn(*a)`` for each ``a``: in this process when ``workers == 1``, else in a pool.

    The pool uses the ``spawn`` start method: Dr.Jit's JIT runs threads, which ``fork`` would
    copy in an undefined state.
    """
    args = list(args)
    if workers == 1:
        for a in args:
            yield fn(*a)
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = {pool.submit(fn, *a) for a in args[: 2 * workers]}
        queue = iter(args[2 * workers:])
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                for a in queue:
                    pending.add(pool.submit(fn, *a))
                    break
                yield future.result()


def run_ray(fn: Callable[..., Any], args: Iterable[tuple], workers: int,
            address: str | None = None) -> Iterator[Any]:
    """Run the tasks on a Ray cluster (``ray.init(address=...)``; a local instance by default).

    ``workers`` bounds the tasks in flight. Ray is imported only here: install the ``ray``
    extra to use this engine.
    """
    try:
        import ray
    except ImportError:
        raise CornersimError("the ray engine needs Ray: pip install 'cornersim[ray]'") from None
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        args = list(args)
        in_flight = [remote.remote(*a) for a in args[:workers]]
        queue = iter(args[workers:])
        while in_flight:
            done, in_flight = ray.wait(in_flight, num_returns=1)
            for a in queue:
                in_flight.append(remote.remote(*a))
                break
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def run_tasks(fn: Callable[..., Any], args: Iterable[tuple], engine: str = "local",
              workers: int = 1, address: str | None = None) -> Iterator[Any]:
    """Dispatch to the named engine (``local`` or ``ray``)."""
    if engine not in ENGINES:
        raise CornersimError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
    if workers < 1:
        raise CornersimError(f"--workers must be at least 1, got {workers}")
    if engine == "ray":
        return run_ray(fn, args, workers, address)
    return run_local(fn, args, workers)
