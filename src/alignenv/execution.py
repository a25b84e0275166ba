"""Execution backends: run independent jobs (chunks of seeded episodes) here, in local
processes, or on a Ray cluster, with the same results.

One seam for everything that flies many seeded episodes (``alignenv evaluate/compare``,
the policy search of ``agents/search.py``, the studies' sweeps)::

    with make_backend("local", workers=2) as backend:
        results = backend.map(fly_chunk, chunks, desc="episodes")

* ``fn`` is a module-level function (picklable by reference) and ``items`` its
  arguments; each call is one *task*.  Results come back in the order of ``items``
  whatever order the tasks finish in, so a run is the same on every backend and any
  number of workers as long as each task is a pure function of its item (seeded
  episodes are: ``env.reset(seed=s)`` gives the same bits whatever ran before).
* A task should carry a batch of episodes (:func:`chunked`), not one: per-task overhead
  (pickling, scheduling; a few ms on Ray) is then paid once per batch.
* Workers keep what is costly to build (an env, a loaded policy) in a per-process cache
  of the module that defines ``fn``; nothing is shared between tasks otherwise.

Backends (``--backend``):

``serial``
    in this process, one task after the other (debugging, tests).
``local``
    the default: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
    processes on this machine; nothing to start.
``ray``
    Ray tasks (``pip install -e ".[ray]"``): ``address=None`` starts a local Ray
    instance with ``workers`` CPUs (``ray.init()``), ``address="ray://host:10001"`` or
    ``"auto"`` joins an existing cluster.  A worker that dies is retried by Ray
    (``max_retries``), so every item is computed exactly once in the result.

:meth:`Backend.iterate` yields ``(index, result)`` as tasks finish, for callers that keep
partial results when interrupted (Ctrl-C).  No gymnasium here; Ray is imported only by
the Ray backend.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

from alignenv.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("serial", "local", "ray")
#: Ray retries of a task whose worker died (system failures; not exceptions of the task).
RAY_MAX_RETRIES = 3


def chunked(items: Sequence[T], size: int) -> list[list[T]]:
    """*items* in consecutive chunks of at most *size* (the last one may be shorter)."""
    if size < 1:
        raise ConfigError(f"chunk size={size!r} is invalid; allowed: an integer >= 1")
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def default_workers() -> int:
    """Worker count when none is given: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class Backend:
    """Runs ``fn(item)`` for every item; see the module docstring."""

    name = "serial"

    def __init__(self, workers: int = 1) -> None:
        self.workers = int(workers)

    def iterate(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Yield ``(index, fn(items[index]))`` as each task finishes."""
        for i, item in enumerate(items):
            yield i, fn(item)

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str | None = None,
            progress: bool = False) -> list[R]:
        """``[fn(item) for item in items]``, computed by the backend, in the items' order."""
        out: list[Any] = [None] * len(items)
        bar = None
        if progress:
            from alignenv.progress import progress_bar

            bar = progress_bar(total=len(items), desc=desc, unit="task")
        try:
            for i, res in self.iterate(fn, items):
                out[i] = res
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return out

    def close(self) -> None:
        """Release the workers (idempotent)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(workers={self.workers})"


class SerialBackend(Backend):
    """In this process, in order."""


def _ignore_sigint() -> None:
    """Pool initializer: Ctrl-C is the parent's to handle (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalBackend(Backend):
    """A pool of ``workers`` processes on this machine.

    The workers ignore Ctrl-C (SIGINT reaches the whole process group): the parent gets
    the ``KeyboardInterrupt``, and :meth:`close` after an unfinished :meth:`iterate`
    terminates the workers instead of waiting for the tasks they are running.
    """

    name = "local"

    def __init__(self, workers: int) -> None:
        super().__init__(workers)
        # "spawn", not the platform's default fork: a parent that has run torch (a loaded
        # SB3 policy) holds thread-pool locks a forked child inherits locked -- measured:
        # `alignenv compare --policies models/default ...` hung in every forked worker.
        self._pool: ProcessPoolExecutor | None = ProcessPoolExecutor(
            self.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_ignore_sigint)
        self._unfinished = False

    def iterate(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        assert self._pool is not None, "backend closed"
        futures: dict[Future[R], int] = {self._pool.submit(fn, it): i
                                         for i, it in enumerate(items)}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield futures[f], f.result()
        finally:
            for f in futures:
                f.cancel()
            if pending or any(not f.done() for f in futures):
                self._unfinished = True

    def close(self) -> None:
        if self._pool is not None:
            if self._unfinished:  # interrupted: do not wait for the running tasks
                # ProcessPoolExecutor has no public way before Python 3.14
                # (terminate_workers()); its _processes maps pid -> Process.
                for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
                    proc.terminate()
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class RayBackend(Backend):
    """Ray tasks on a local Ray instance (``address=None``) or an existing cluster."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ConfigError("--backend='ray' needs Ray: pip install -e \".[ray]\" "
                              "(pinned in constraints.txt)") from exc
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                # A local instance: Ray binds it to this machine's own address (it resolves
                # localhost to the node's IP); nothing leaves the machine.
                kwargs["num_cpus"] = workers or default_workers()
            else:
                _probe(address)
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc)
                raise ConfigError(f"--ray-address={address!r}: cannot connect to a Ray "
                                  f"cluster there ({first})") from exc
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        super().__init__(workers or cpus)
        self._remote: dict[Callable[..., Any], Any] = {}

    def _task(self, fn: Callable[..., Any]) -> Any:
        if fn not in self._remote:
            self._remote[fn] = self._ray.remote(max_retries=RAY_MAX_RETRIES,
                                                num_cpus=1)(fn)
        return self._remote[fn]

    def iterate(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        ray = self._ray
        task = self._task(fn)
        refs = {task.remote(it): i for i, it in enumerate(items)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    yield refs[ref], ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False


def _probe(address: str, timeout: float = 5.0) -> None:
    """Refuse an unreachable ``host:port`` or ``ray://host:port`` address at once (Ray itself
    retries a dead address for minutes); ``auto`` and other forms are left to Ray."""
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ConfigError(f"--ray-address={address!r}: nothing answers at {hostport} "
                          f"({exc.strerror or type(exc).__name__}); start the cluster with "
                          f"'ray start --head' or pass its address") from exc


def check_backend(name: str = "local", workers: int | None = None,
                  address: str | None = None) -> None:
    """Refuse what :func:`make_backend` would refuse without starting or joining
    anything (a bad name, ``workers < 1``, an address without ``ray``); Ray's presence
    and the address itself are checked when the Ray backend is made."""
    if name not in BACKENDS:
        raise ConfigError(f"--backend={name!r} is invalid; allowed: {', '.join(BACKENDS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"--workers={workers!r} is invalid; allowed: an integer >= 1")
    if address is not None and name != "ray":
        raise ConfigError(f"--ray-address={address!r} is only for --backend ray "
                          f"(got --backend {name})")


def make_backend(name: str = "local", workers: int | None = None,
                 address: str | None = None) -> Backend:
    """The backend *name* (one of :data:`BACKENDS`) with *workers* workers.

    ``workers=None``: one per CPU this process may use (``local``, a local Ray
    instance) or the cluster's CPUs (Ray with an *address*).  *address* is only for
    ``ray``.  Errors are :class:`~alignenv.errors.ConfigError` naming the option.
    """
    check_backend(name, workers, address)
    if name == "serial":
        return SerialBackend(1)
    if name == "local":
        return LocalBackend(workers or default_workers())
    return RayBackend(workers, address)


__all__ = ["BACKENDS", "Backend", "LocalBackend", "RayBackend", "SerialBackend",
           "check_backend", "chunked", "default_workers", "make_backend"]
