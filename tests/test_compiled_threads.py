"""Runs on several threads of one process (a Dask worker's default) give each run's own result: the compiled
engine's buffers and solvers are shared per process, so its runs take turns (``Engine.lock``)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from gmt_mpc import config
from gmt_mpc.sim.loop import simulate


def test_runs_on_threads_are_the_runs_made_one_after_another():
    sc = config.load("paper-nominal", duration_s=12.0)
    seeds = list(range(8))

    def run(seed: int) -> list[np.ndarray]:
        res = simulate(replace(sc, seed=seed), progress=False, engine="compiled")
        return [np.asarray(res.vehicles[v].control) for v in sc.vehicles]

    alone = [run(s) for s in seeds]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(run, seeds))
    for seed, a, b in zip(seeds, alone, threaded, strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y, equal_nan=True), f"seed {seed} differs on a thread"
    assert not np.array_equal(alone[0][0], alone[1][0])  # the seeds differ: a mix-up would show
