"""Stopping on a signal: Ctrl-C, SIGTERM and SIGHUP as one stop, held during short writes, and recorded.

A batch scheduler sends SIGTERM, a closed terminal SIGHUP; the command treats both like Ctrl-C
(:func:`stopping_on_signals`). A stop is recorded, so that an error a C extension makes of the
KeyboardInterrupt raised inside its call (SWIG reports a failed argument conversion) is still known to be
the stop (:func:`stopped_by_signal`). :func:`deferred_signals` holds them while a summary or a manifest is
written, then delivers them. A Ctrl-C that a C library took with its own handler is given back with
:func:`retake_sigint`.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")

#: The signals that stop a command the way Ctrl-C does.
SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


@contextlib.contextmanager
def _handled(signals: Iterable[int], handler: Callable[[int, Any], Any]) -> Iterator[None]:
    """``handler`` for each of ``signals`` for the duration of the block, then the handlers they had; a stop
    that lands while they are installed leaves those installed so far restored."""
    old: dict[int, Any] = {}
    try:
        for s in signals:
            old[s] = signal.signal(s, handler)
        yield
    finally:
        for s, before in old.items():
            signal.signal(s, before)


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP for the duration of the block, then deliver them.

    For short writes that must not be cut (a summary, a manifest). Outside the main thread (where Python
    cannot set handlers) the block runs unprotected.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    try:
        with _handled(SIGNALS, lambda signum, _frame: caught.append(signum)):
            yield
    finally:
        first: BaseException | None = None
        for s in dict.fromkeys(caught):  # every one held is delivered; the first exception a handler raises is
            try:  # raised after the others were delivered
                signal.raise_signal(s)
            except BaseException as exc:
                first = first or exc
        if first is not None:
            raise first


def held_whole(step: Callable[[], T]) -> tuple[T, bool]:
    """``step()`` run whole under :func:`deferred_signals`, whatever stop signals arrive: ``(its value, whether
    one came)``.

    A signal held while ``step`` ran is delivered after it and counted here, not raised. One that lands before
    the signals are held (a few bytecodes as the block is entered: Python's handler raises KeyboardInterrupt
    there) comes before ``step`` started, so ``step`` is run then. For last writes that a stop must not lose
    (a run's logs closed and its streamed files finished). A KeyboardInterrupt that ``step`` raises itself
    (none can come from a held signal) is raised; so is an error ``step`` raises, unless a stop was held
    meanwhile, whose KeyboardInterrupt then replaces it (the error is its ``__context__``).

    Where it stops holding: inside an outer :func:`deferred_signals` block the signals are held by that block,
    so a stop is reported by it, after, not counted here; and a second signal within the few bytecodes after
    the block (the bookkeeping of this function, or :func:`deferred_signals` putting the handlers back)
    escapes as a KeyboardInterrupt, or, when it lands as the handlers are put back, leaves a later one held.
    """
    stopped = False
    while True:
        started = finished = False
        try:
            with deferred_signals():
                started = True
                value = step()
                finished = True
        except KeyboardInterrupt:
            if started and not finished:
                raise
            stopped = True
            if not finished:
                continue
        return value, stopped


_STOPS: list[int] = []  # the stop signals received while stopping_on_signals() is active


def _stop(signum: int, _frame: object) -> None:
    _STOPS.append(signum)
    raise KeyboardInterrupt


@contextlib.contextmanager
def stopping_on_signals(signals: tuple[int, ...] = SIGNALS, only_default: bool = False) -> Iterator[None]:
    """While the block runs (main thread), ``signals`` raise KeyboardInterrupt and are recorded.

    The record (:func:`stop_requested`) lets code tell an exception a signal caused from a failure: a C
    extension may turn the KeyboardInterrupt raised inside its call into an error of its own (SWIG
    reports a failed argument conversion). With ``only_default``, only signals that have Python's default
    Ctrl-C handler are taken over (the semantics stay the same).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    outer = any(signal.getsignal(s) is _stop for s in SIGNALS)
    if not outer:
        _STOPS.clear()
    keep = (signal.default_int_handler, _stop)
    try:
        with _handled((s for s in signals if not only_default or signal.getsignal(s) in keep), _stop):
            yield
    finally:
        if not outer:
            _STOPS.clear()


def signal_name(signum: int) -> str:
    """``"SIGKILL"`` for 9; ``"signal 40"`` for a signal Python has no name for (the real-time ones)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def stop_requested() -> int | None:
    """The last stop signal received under :func:`stopping_on_signals`, or None."""
    return _STOPS[-1] if _STOPS else None


def stops_received() -> int:
    """How many stop signals :func:`stopping_on_signals` has received (the mark for :func:`stopped_by_signal`'s
    ``since``)."""
    return len(_STOPS)


def stopped_by_signal(exc: BaseException, since: int = 0) -> bool:
    """Whether ``exc`` is a stop: a KeyboardInterrupt, or any error raised after a stop signal arrived, after
    the first ``since`` of them (:func:`stops_received` as a call began: a stop a caller caught and went on
    from does not count again)."""
    return isinstance(exc, KeyboardInterrupt) or len(_STOPS) > since




def retake_sigint() -> None:
    """Send SIGINT again, to the main thread and the handler Python has now: call it when a C library reports
    that it was interrupted.

    OSQP, SCS and ECOS (and CasADi's OSQP plugin) install their own SIGINT handler for the length of a solve,
    end the solve early when a Ctrl-C arrives, and report it only in their status; Python's handler never
    runs. Sent again, the signal is what it would have been without the library: a recorded stop under
    :func:`stopping_on_signals`, a KeyboardInterrupt under Python's default handler, and, where SIGINT is
    ignored (a sweep's workers), nothing more than the solve the library cut short, which the fallback policy
    answers (docs/reliability.md, "Where a stop signal is not kept"). From another thread (a Dask worker's
    task) it reaches the main thread at once rather than when the task ends.
    """
    signal.pthread_kill(threading.main_thread().ident or 0, signal.SIGINT)


def reclaim_sigint() -> None:
    """Install SIGINT's Python handler again at the C level (main thread only): ECOS leaves its own handler
    installed after some exits (``ECOS_OUTCONE``, ``ECOS_FATAL``: they return without removing it), and every
    later Ctrl-C of the process would be taken by it."""
    if threading.current_thread() is threading.main_thread():
        handler = signal.getsignal(signal.SIGINT)
        if handler is not None:
            signal.signal(signal.SIGINT, handler)
