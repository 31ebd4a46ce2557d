"""The compiled engine against the Python engine: the same summary and time series to 1e-9.

The two engines share the definitions (sim/vehicle.py's guidance_law, sim/inner.py's period) but evaluate
them differently: the Python engine on floats with the exact solver called per QP, the compiled one as one
CasADi graph with the exact solver's enumeration inside. Most tests run the graph uncompiled (conftest);
``test_compiled_binary_agrees`` compiles it.
"""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gmt_mpc import config
from gmt_mpc.config import sources
from gmt_mpc.errors import GmtMpcError
from gmt_mpc.metrics import WALL_TIME_FIELDS, summarise
from gmt_mpc.sim import compiled, jit
from gmt_mpc.sim.loop import GUIDANCE_COLUMNS, choose_engine, simulate
from tests import reference
from tests.conftest import LOW_START

TOL = 1e-9
#: Fields that say how a run was computed, not what it computed.
HOW = (*WALL_TIME_FIELDS, "engine", "python_qp_steps", "compiled_c", "qp_solve_us")
QP_US = GUIDANCE_COLUMNS.index("qp_us")


def _close(a, b, path=""):
    """Summaries equal, numbers to TOL (None and NaN alike)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if k not in HOW:
                _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=TOL, abs_tol=TOL), (path, a, b)
    else:
        assert a == b, (path, a, b)


def assert_same_run(a, b):
    """Same steps, divergence, QP calls, summary and time series (the QP time aside) to TOL."""
    assert (a.steps, a.diverged_at_s, a.diverged_vehicle) == (b.steps, b.diverged_at_s, b.diverged_vehicle)
    _close(summarise(a), summarise(b))
    for v in a.vehicles:
        np.testing.assert_allclose(a.vehicles[v].control, b.vehicles[v].control, rtol=TOL, atol=TOL, err_msg=v)
        ga, gb = (np.delete(r.vehicles[v].guidance, QP_US, 1) for r in (a, b))
        np.testing.assert_allclose(ga, gb, rtol=TOL, atol=TOL, err_msg=v)
        np.testing.assert_allclose(a.qp_calls[v], b.qp_calls[v], rtol=TOL, atol=TOL, err_msg=v)


def both(name, *overrides):
    sc = config.load(name, list(overrides))
    a = simulate(sc, progress=False, engine="compiled")
    b = simulate(sc, progress=False, engine="python")
    assert (a.engine, b.engine) == ("compiled", "python")
    return a, b


@pytest.mark.parametrize("name", sorted(sources.bundled()))
def test_engines_agree_on_every_bundled_scenario(name):
    a, b = both(name, "duration_s=40")
    assert_same_run(a, b)


def test_engines_agree_where_the_qps_bind_and_python_settles_the_infeasible_ones():
    """The constrained scenario: x, y and z QPs solved in the graph, and softened (infeasible) altitude QPs
    sent to Python and counted."""
    a, b = both("constrained", "duration_s=120")
    assert_same_run(a, b)
    s = summarise(a)["vehicles"]["proposed"]
    assert min(s["qp_calls"].values()) > 0 and s["qp_softened"] > 0
    assert a.python_qp_steps == sum(summarise(a)["vehicles"][v]["qp_softened"] for v in a.vehicles)
    assert summarise(a)["python_qp_steps"] == a.python_qp_steps > 0


def test_engines_agree_when_only_the_second_vehicle_needs_python():
    """The vehicles in the other order: only the second (proposed) has QPs the graph hands to Python, so a
    chunk must stop at the second vehicle's alert as at the first's (each vehicle has its own period)."""
    a, b = both("constrained", "duration_s=120", 'vehicles=["fixed-altitude", "proposed"]')
    s = summarise(a)["vehicles"]
    assert s["fixed-altitude"]["qp_softened"] == 0 < s["proposed"]["qp_softened"] == a.python_qp_steps
    assert_same_run(a, b)


def test_compiled_engine_reproduces_the_stored_reference_run():
    stored = np.load(reference.PATH)
    sc = config.load("paper-nominal", list(reference.OVERRIDES))
    now = reference.arrays(simulate(sc, progress=False, engine="compiled"))
    assert stored.files == list(now)
    for key in stored.files:
        a, b = stored[key], now[key]
        cols = [i for i in range(a.shape[1]) if not (key.endswith("guidance") and i == QP_US)]
        np.testing.assert_allclose(b[:, cols], a[:, cols], rtol=TOL, atol=TOL, err_msg=key)


@pytest.mark.parametrize("overrides", [
    ("sensors.dropout_probability=0.4",),  # missing fixes: the held fix
    ("translational.discretization=\"euler\"", *LOW_START),  # a dropped row (C B = 0) in every altitude QP
    ("translational.fallback_rule=\"paper\"", *LOW_START),
    ("translational.input_bounds=false", *LOW_START),
    ("vehicles=[\"fixed-altitude\"]",),
])
def test_engines_agree_on_the_fault_paths(overrides):
    a, b = both("paper-nominal", "duration_s=15", *overrides)
    assert_same_run(a, b)


def test_engines_agree_on_a_divergence():
    a, b = both("paper-literal")  # diverges at 0.3 s
    assert a.diverged_at_s is not None
    assert_same_run(a, b)


def test_engines_agree_on_a_slow_divergence_until_it_amplifies_rounding():
    """Quad1 diverges at 51 s on steep hills without input bounds. The divergence is an instability: it
    amplifies the engines' rounding differences (1e-16) by about 1e8 over its last ten seconds, so the
    engines agree to 1e-9 for the first 40 s and on when and which vehicle diverged."""
    a, b = both("paper-accel-error", "duration_s=60", "terrain.kind=\"hills\"", "terrain.amplitude_m=4.0",
                "terrain.wavelength_m=30.0")
    assert a.diverged_vehicle == b.diverged_vehicle == "proposed"
    assert a.diverged_at_s == b.diverged_at_s and a.steps == b.steps
    for v in a.vehicles:
        np.testing.assert_allclose(a.vehicles[v].control[:4000], b.vehicles[v].control[:4000], rtol=TOL, atol=TOL)
        np.testing.assert_allclose(np.delete(a.vehicles[v].guidance[:400], QP_US, 1),
                                   np.delete(b.vehicles[v].guidance[:400], QP_US, 1), rtol=TOL, atol=TOL)


@settings(max_examples=8)
@given(seed=st.integers(0, 10_000), eps=st.floats(1.0, 3.0), alpha=st.floats(0.3, 0.9), dz0=st.floats(2.5, 4.0),
       lo=st.floats(0.1, 0.35), tilt=st.floats(0.3, 1.0), dropout=st.sampled_from([0.0, 0.2]),
       mode=st.sampled_from(["uniform", "bias", "none"]), z=st.floats(1.0, 6.0))
def test_engines_agree_on_random_variations(seed, eps, alpha, dz0, lo, tilt, dropout, mode, z):
    a, b = both("constrained", "duration_s=20", f"seed={seed}", f"guidance.epsilon_m={eps}",
                f"translational.alpha={alpha}", f"guidance.dz0_m={dz0}", f"translational.collective_range=[{lo},0.7]",
                f"translational.tilt_fraction={tilt}", f"sensors.dropout_probability={dropout}",
                f"sensors.mode=\"{mode}\"", f"initial.xi=[{z},0.0,0.5,0.0,0.5,0.0]", "initial.allow_below_eq19=true")
    assert_same_run(a, b)


def test_default_engine_is_the_fastest_that_supports_the_backend():
    assert choose_engine(config.load("paper-nominal")) == "compiled"
    assert choose_engine(config.load("paper-nominal", ['translational.qp_solver="osqp"'])) == "python"
    with pytest.raises(GmtMpcError, match="engine"):
        choose_engine(config.load("paper-nominal", ['translational.qp_solver="osqp"']), "compiled")
    with pytest.raises(GmtMpcError, match="engine"):
        choose_engine(config.load("paper-nominal"), "fast")


def test_a_sweep_reuses_the_built_graph_across_seeds():
    e1 = compiled.engine(config.load("paper-nominal", ["seed=1"]))
    e2 = compiled.engine(config.load("paper-nominal", ["seed=2", "duration_s=10", "sensors.mode=\"bias\""]))
    e3 = compiled.engine(config.load("paper-nominal", ["guidance.epsilon_m=2.5"]))
    assert e1 is e2 and e3 is not e1


def _tiny(gain):
    x = ca.SX.sym("x", 2)
    return ca.Function("gmt_period", [x], [gain * x])


def test_compiled_binary_cache_is_keyed_by_the_graph(tmp_path, monkeypatch):
    """A binary is compiled once per graph and reused; a changed graph gets a new one."""
    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    cc = jit.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path))
    src_a, src_b = jit.c_source(_tiny(2.0)), jit.c_source(_tiny(3.0))
    path_a, secs = jit.compile_source(src_a, cc)
    assert secs > 0 and path_a.exists()
    again, secs2 = jit.compile_source(src_a, cc)
    assert again == path_a and secs2 == 0.0  # cached
    path_b, secs3 = jit.compile_source(src_b, cc)
    assert path_b != path_a and secs3 > 0  # the graph changed: a new binary
    f = ca.external("gmt_period", str(path_b))
    assert float(f([1.0, 2.0])[1]) == 6.0
    # the real graph: its source changes with a parameter of the graph, not with the seed
    key = [jit.c_source(*compiled.graph(sc)[0])
           for sc in (config.load("paper-nominal", ["seed=4"]), config.load("paper-nominal", ["seed=5"]),
                      config.load("paper-nominal", ["guidance.epsilon_m=2.5"]))]
    assert key[0] == key[1] != key[2]


def test_compiled_binary_agrees(monkeypatch):
    """The compiled binary (not the virtual machine) against the Python engine."""
    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    if jit.compiler() is None:
        pytest.skip("no C compiler")
    sc = config.load("paper-nominal", ["duration_s=10", *LOW_START])
    eng = compiled._build(sc)
    assert eng.binary is not None and eng.binary.exists()
    monkeypatch.setitem(compiled._ENGINES, compiled.graph_key(sc), eng)
    a, b = simulate(sc, progress=False, engine="compiled"), simulate(sc, progress=False, engine="python")
    assert_same_run(a, b)


def test_cli_engine_flag(tmp_path, capsys):
    from gmt_mpc import cli

    out = tmp_path / "run"
    assert cli.main(["run", "--set", "duration_s=2", "--engine", "python", "--no-plots", "--quiet",
                     "--out", str(out)]) == 0
    import json

    assert json.loads((out / "summary.json").read_text())["engine"] == "python"
    code = cli.main(["run", "--set", "duration_s=2", "--engine", "compiled", "--qp-solver", "osqp", "--quiet",
                     "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("gmt-mpc: error: --engine ('compiled') needs")
    assert not (tmp_path / "bad").exists()


def test_the_summary_says_whether_the_graph_ran_as_compiled_c(monkeypatch):
    """``compiled_c``: False when the graph runs uncompiled (the suite's GMT_MPC_CC=none) and for the Python
    engine; True when the engine holds a compiled library."""
    import dataclasses
    from pathlib import Path

    from gmt_mpc.sim import compiled

    sc = config.load("paper-nominal", ["duration_s=1"])
    assert summarise(simulate(sc, progress=False, engine="compiled"))["compiled_c"] is False
    assert summarise(simulate(sc, progress=False, engine="python"))["compiled_c"] is False
    real = compiled.engine(sc)
    monkeypatch.setattr(compiled, "engine", lambda s: dataclasses.replace(real, binary=Path("gmt_period_x.so")))
    assert summarise(simulate(sc, progress=False, engine="compiled"))["compiled_c"] is True
