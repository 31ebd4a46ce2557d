"""Where a sweep's runs execute: local worker processes, or a dask.distributed cluster.

Both call ``fn(*args, item)`` for each item and yield ``(item, result)`` as results arrive, in any order;
``result`` is :class:`Lost` when the process running the item died (killed, out of memory).

:class:`LocalWorkers` holds one item per worker process, over a pipe, so a worker that dies costs exactly
its item, and a new worker replaces it. (``concurrent.futures.ProcessPoolExecutor`` breaks as a whole
when one worker dies and cannot say which item that worker held.) The workers ignore SIGINT, SIGTERM and
SIGHUP: a signal to the process group is for the parent, which then kills them; and each exits by itself
when its parent is gone, even after ``kill -9``.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from .errors import ConfigError, GmtMpcError
from .stops import SIGNALS, signal_name

#: Seconds between a worker's checks that its parent is still there.
ORPHAN_POLL_S = 0.5
#: The thread-count variables of OpenMP, the BLAS libraries and the compiled engine's vehicles
#: (:func:`gmt_mpc.sim.compiled.threads`), set to 1 in every worker.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "GMT_MPC_THREADS")


def one_thread() -> None:
    """Cap OpenMP, BLAS and the compiled engine at one thread in this process: the libraries loaded already
    (``threadpoolctl``), those loaded later and the compiled runs (the variables). Workers share the cores;
    threads inside each would fight over them (the NNLS path lost 30x to it on busy cores)."""
    from threadpoolctl import threadpool_limits

    os.environ.update(dict.fromkeys(THREAD_VARIABLES, "1"))
    threadpool_limits(1)


@functools.cache
def _one_thread_once() -> None:
    """:func:`one_thread`, once per process."""
    one_thread()


def _capped(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a Dask worker, with OpenMP and BLAS capped at one thread in its process first (a Dask
    worker's threads, like local workers, share the cores)."""
    _one_thread_once()
    return fn(*args)


@dataclass(frozen=True)
class Lost:
    """The result of an item whose worker died: ``why`` says how (``killed by SIGKILL``)."""

    why: str


def _serve(conn: Connection, fn: Callable[..., Any], args: tuple[Any, ...], parent: int) -> None:
    """A worker process: calls ``fn(*args, item)`` for each item it receives until told to stop, or orphaned."""
    for s in SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)  # blocked by the parent while it started this one
    one_thread()
    threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True).start()
    while True:
        try:
            item = conn.recv()
        except EOFError:
            return
        if item is None:
            return
        conn.send(fn(*args, item))


def _exit_when_orphaned(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL_S)
    os._exit(1)


def _reap(proc: Any, conn: Connection) -> Lost:
    """Join a dead worker and say how it ended."""
    proc.join()
    conn.close()
    code = proc.exitcode
    return Lost(f"killed by {signal_name(-code)}" if code and code < 0 else f"exit code {code}")


class LocalWorkers:
    """Up to ``n`` spawned worker processes, each holding one item at a time."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.ctx = multiprocessing.get_context("spawn")

    def _start(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, Connection]:
        mine, theirs = self.ctx.Pipe()
        proc = self.ctx.Process(target=_serve, args=(theirs, fn, args, os.getpid()), daemon=True)
        # blocked (not ignored) here: the child starts with them blocked, and a signal for us waits, not lost
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
        try:
            proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        theirs.close()
        return proc, mine

    def run(self, fn: Callable[..., Any], args: tuple[Any, ...], items: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        """``(item, fn(*args, item))`` or ``(item, Lost)`` as they finish; the workers are killed at the end."""
        todo, idle = deque(items), []
        busy: dict[Connection, tuple[Any, Any]] = {}
        try:
            while todo or busy:
                while todo and len(busy) < self.n:
                    fresh = not idle
                    proc, conn = idle.pop() if idle else self._start(fn, args)
                    item = todo.popleft()
                    try:
                        conn.send(item)
                    except OSError:  # the worker died: an idle one costs nothing, a fresh one its item
                        lost = _reap(proc, conn)
                        if fresh:
                            yield item, lost
                        else:
                            todo.appendleft(item)
                        continue
                    busy[conn] = (proc, item)
                for conn in wait(list(busy)):
                    proc, item = busy.pop(conn)  # type: ignore[index]
                    try:
                        result = conn.recv()  # type: ignore[union-attr]
                    except (EOFError, OSError):  # the worker died with this item
                        yield item, _reap(proc, conn)  # type: ignore[arg-type]
                        continue
                    idle.append((proc, conn))
                    yield item, result
        finally:
            for proc, _ in [*idle, *busy.values()]:
                proc.kill()
            for proc, _ in [*idle, *busy.values()]:
                proc.join()


class DaskWorkers:
    """A dask.distributed cluster, connected on creation (a bad address fails before anything is written).

    Each item runs with OpenMP and BLAS capped at one thread in its worker process. A worker may run items on
    several threads: the compiled engine's runs then take turns in each process (``Engine.lock``), so a
    worker of one thread per core (``dask worker --nthreads 1 --nworkers N``) uses the cores best.
    """

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError as exc:
            raise ConfigError("dask needs dask.distributed: pip install 'gmt-mpc[sweep]'") from exc
        try:
            self.client = Client(address, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise GmtMpcError(f"cannot connect to the Dask scheduler at {address!r}: {exc}") from None

    def run(self, fn: Callable[..., Any], args: tuple[Any, ...], items: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        """As :meth:`LocalWorkers.run`; Dask retries an item whose worker died, then reports it Lost."""
        from distributed import as_completed

        futures = {self.client.submit(_capped, fn, *args, item, pure=False): item for item in items}
        try:
            for fut in as_completed(futures):
                try:
                    yield futures[fut], fut.result()
                except Exception as exc:  # KilledWorker: the item's workers died
                    yield futures[fut], Lost(f"{type(exc).__name__}: {exc}")
        finally:
            self.client.cancel(list(futures))

    def close(self) -> None:
        self.client.close()
