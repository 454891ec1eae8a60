"""Engines that run per-sample tasks: in-process, a local process pool, or a Ray cluster.

Every engine runs the same pure task function on the same arguments and hands its return value
back to the caller (the driver), which alone writes files: a task never touches the output
folder, so a cluster needs no file system shared by its nodes. Results come back in completion
order, each as ``(node, value)`` where ``node`` names where it ran (this host, or a Ray node
id); the caller does not depend on that order. Arguments are consumed lazily, at most a few
tasks ahead of the results.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import multiprocessing
import os
import platform
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from cornersim.errors import CornersimError

ENGINES = ("local", "ray")

#: Seconds to wait for a Ray cluster's address to accept a connection.
CONNECT_TIMEOUT_S = 10.0

#: ``prctl`` option that sends a signal to a process when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process exit when the process ``parent_pid`` that started it dies.

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere a daemon thread polls :func:`os.getppid` once a second. Either way a worker never
    outlives a driver killed with SIGKILL. A pool worker's initializer.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    else:  # pragma: no cover - the test machines run Linux
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, name="die-with-parent", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)


def run_local(fn: Callable[..., Any], args: Iterable[tuple], workers: int
              ) -> Iterator[tuple[str, Any]]:
    """Run ``fn(*a)`` for each ``a``: in this process when ``workers == 1``, else in a pool.

    The pool uses the ``spawn`` start method: Dr.Jit's JIT runs threads, which ``fork`` would
    copy in an undefined state. Its workers die with this process (:func:`die_with_parent`).
    """
    node = platform.node()
    if workers == 1:
        for a in args:
            yield node, fn(*a)
        return
    queue = iter(args)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        pending = {pool.submit(fn, *a) for a in itertools.islice(queue, 2 * workers)}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    for a in itertools.islice(queue, 1):
                        pending.add(pool.submit(fn, *a))
                    yield node, future.result()
        except BaseException:  # a failed task or write, or an interrupt: stop the rest
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _with_node(fn: Callable[..., Any], *args: Any) -> tuple[str, Any]:
    """Run ``fn(*args)`` in a Ray task; return the task's node id with its value."""
    import ray

    return ray.get_runtime_context().get_node_id(), fn(*args)


def check_address(address: str | None, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Check that a Ray address (``HOST:PORT`` or ``ray://HOST:PORT``) accepts a connection.

    ``None`` (start a local instance) and ``auto`` (the cluster this machine belongs to) are
    left to Ray.

    Raises
    ------
    CornersimError
        One line, within ``timeout_s`` seconds, when the address is malformed or unreachable:
        Ray itself retries for minutes.
    """
    if address is None or address == "auto":
        return
    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CornersimError(f"--address {address!r}: expected HOST:PORT (or ray://HOST:PORT "
                             "or auto)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except socket.gaierror as exc:
        raise CornersimError(f"cannot reach the Ray cluster at {address}: unknown host "
                             f"({exc.strerror})") from None
    except TimeoutError:
        raise CornersimError(f"cannot reach the Ray cluster at {address}: no answer within "
                             f"{timeout_s:g} s") from None
    except OSError as exc:
        raise CornersimError(f"cannot reach the Ray cluster at {address}: "
                             f"{exc.strerror or exc}") from None


def _connect_ray(workers: int, address: str | None) -> bool:
    """``ray.init`` unless already connected; True when this call connected."""
    try:
        import ray
    except ImportError:
        raise CornersimError("the ray engine needs Ray: pip install 'cornersim[ray]'") from None
    if ray.is_initialized():
        return False
    check_address(address)
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
    if address:
        kwargs["address"] = address
    else:
        # A local instance is this machine's alone: keep it on the loopback interface.
        kwargs["num_cpus"] = workers
        kwargs["_node_ip_address"] = "127.0.0.1"
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        text = str(exc).strip().splitlines()
        where = address or "a local instance"
        reason = text[0] if text else type(exc).__name__
        raise CornersimError(f"cannot connect to the Ray cluster at {where}: {reason}") from None
    return True


def run_ray(fn: Callable[..., Any], args: Iterable[tuple], workers: int,
            address: str | None = None) -> Iterator[tuple[str, Any]]:
    """Run the tasks on a Ray cluster (``ray.init(address=...)``; a local instance by default).

    ``workers`` bounds the tasks in flight. Each task's value travels back to this process
    through Ray's object store. Ray is imported only here: install the ``ray`` extra to use
    this engine.
    """
    import ray
    from ray.exceptions import RayError, RayTaskError

    started = _connect_ray(workers, address)
    in_flight: list = []
    try:
        remote = ray.remote(num_cpus=1)(_with_node)
        queue = iter(args)
        in_flight = [remote.remote(fn, *a) for a in itertools.islice(queue, workers)]
        while in_flight:
            done, in_flight = ray.wait(in_flight, num_returns=1)
            for a in itertools.islice(queue, 1):
                in_flight.append(remote.remote(fn, *a))
            try:
                node, value = ray.get(done[0])
            except RayTaskError as exc:  # the task raised: a bad sample is one line
                if isinstance(exc.cause, CornersimError):
                    raise CornersimError(str(exc.cause)) from None
                raise
            except RayError as exc:  # a node or worker was lost
                text = str(exc).strip().splitlines()
                raise CornersimError(f"the Ray cluster failed: {text[0] if text else exc!r}"
                                     ) from None
            yield node, value
    finally:
        for ref in in_flight:
            with contextlib.suppress(Exception):
                ray.cancel(ref)
        if started:
            ray.shutdown()


def _check_name_and_count(engine: str, workers: int) -> None:
    if engine not in ENGINES:
        raise CornersimError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
    if workers < 1:
        raise CornersimError(f"--workers must be at least 1, got {workers}")


def check_engine(engine: str, workers: int, address: str | None = None) -> None:
    """Refuse an unknown engine, a worker count below 1 or an unreachable Ray address.

    Raises
    ------
    CornersimError
        One line, before any work.
    """
    _check_name_and_count(engine, workers)
    if engine == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise CornersimError("the ray engine needs Ray: pip install 'cornersim[ray]'"
                                 ) from None
        check_address(address)


def run_tasks(fn: Callable[..., Any], args: Iterable[tuple], engine: str = "local",
              workers: int = 1, address: str | None = None) -> Iterator[tuple[str, Any]]:
    """Dispatch to the named engine (``local`` or ``ray``); yield ``(node, value)`` pairs.

    The Ray engine checks ``address`` (:func:`check_address`) when it connects.
    """
    _check_name_and_count(engine, workers)
    if engine == "ray":
        return run_ray(fn, args, workers, address)
    return run_local(fn, args, workers)
