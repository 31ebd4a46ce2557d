"""Sweep workers run OpenMP and BLAS on one thread, whatever the parent's environment says."""

import os

import numpy as np  # loaded in the worker before it serves: its BLAS pool is limited, not only the variables

from gmt_mpc.workers import THREAD_VARIABLES, LocalWorkers


def threads(_item):
    """In a worker: the thread-count variables and the threads of every thread pool loaded (numpy's BLAS)."""
    from threadpoolctl import threadpool_info

    np.ones((64, 64)) @ np.ones((64, 64))
    return {v: os.environ.get(v) for v in THREAD_VARIABLES}, [p["num_threads"] for p in threadpool_info()]


def test_workers_cap_blas_and_openmp_at_one_thread(monkeypatch):
    for v in THREAD_VARIABLES:
        monkeypatch.setenv(v, "2")
    (_, (env, pools)), = list(LocalWorkers(1).run(threads, (), [0]))
    assert env == dict.fromkeys(THREAD_VARIABLES, "1")
    assert pools and set(pools) == {1}
