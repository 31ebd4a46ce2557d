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


def test_threads_asking_for_a_cold_engine_at_once_build_it_once(monkeypatch):
    """Four threads start a run on an engine not built yet: one builds it, the others wait for it, and every
    run is the run made alone."""
    import threading

    from gmt_mpc.sim import compiled

    sc = config.load("paper-nominal", duration_s=3.0)
    alone = [np.asarray(simulate(replace(sc, seed=s), progress=False, engine="compiled").vehicles["proposed"].control)
             for s in range(4)]
    monkeypatch.setattr(compiled, "_ENGINES", {})
    builds, real = [], compiled._build
    start = threading.Barrier(4)

    def slow_build(scenario):
        builds.append(scenario.seed)
        return real(scenario)

    monkeypatch.setattr(compiled, "_build", slow_build)

    def run(seed: int) -> np.ndarray:
        start.wait()
        return np.asarray(simulate(replace(sc, seed=seed), progress=False, engine="compiled").vehicles["proposed"]
                          .control)

    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(run, range(4)))
    assert len(builds) == 1
    for a, b in zip(alone, threaded, strict=True):
        assert np.array_equal(a, b, equal_nan=True)
