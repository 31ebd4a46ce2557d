"""compiled._together: a Ctrl-C that lands while the main thread waits for the other vehicles' chunks is
raised once they are done, never lost (round ten: its mutant `interrupted and exc` swallowed it; a file of its
own, as mutmut 3.10 retries every verdict of the functions an edited test file covered)."""

from __future__ import annotations

import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from gmt_mpc.sim import compiled


@pytest.fixture
def python_handler():
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_a_ctrl_c_during_the_wait_is_raised_after_the_other_threads_finish(python_handler):
    done: list[str] = []
    main = threading.main_thread().ident

    def slow_chunk() -> None:  # on the pool: the Ctrl-C lands while the main thread waits for it
        time.sleep(0.1)
        signal.pthread_kill(main, signal.SIGINT)
        time.sleep(0.2)
        done.append("pool")

    with ThreadPoolExecutor(1) as pool:
        with pytest.raises(KeyboardInterrupt):
            compiled._together([lambda: done.append("main"), slow_chunk], pool)
        assert done == ["main", "pool"]  # raised only once the pool's chunk was done
