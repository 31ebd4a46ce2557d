"""Bad input and faults, tried the way a user breaks things: fuzzed scenarios, sensor dropouts, infeasible
QPs, Ctrl-C."""

import json
import math
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gmt_mpc import build, config
from gmt_mpc.errors import ConfigError, LemmaWarning
from gmt_mpc.metrics import summarise
from gmt_mpc.sim.loop import GUIDANCE_COLUMNS, simulate
from tests.conftest import LOW_START

BASES = [config.read(name) for name in ("paper-nominal", "paper-accel-error", "terrain", "paper-literal")]
KEYS = [  # every (section, key) of the schema, for mutations that hit real keys
    (section, key)
    for section, sub in config.to_dict(config.Scenario()).items() if isinstance(sub, dict)
    for key in sub
]
values = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                   st.booleans(), st.lists(st.floats(-10, 10), max_size=7), st.just({}), st.just([[1, 2]]),
                   st.just({"a": 1}), st.sampled_from(["1s", "0.3s", "exact", "euler", "hills", "-1s", "nan"]))


@st.composite
def mutated(draw):
    data = json.loads(json.dumps(draw(st.sampled_from(BASES))))  # deep copy
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["set", "delete", "unknown", "top"]))
        section, key = draw(st.sampled_from(KEYS))
        sub = data.setdefault(section, {})
        if kind != "top" and not isinstance(sub, dict):  # an earlier mutation replaced the whole section
            continue
        if kind == "set":
            sub[key] = draw(values)
        elif kind == "delete":
            sub.pop(key, None)
        elif kind == "unknown":
            sub[draw(st.text(min_size=1, max_size=5))] = draw(values)
        else:
            data[draw(st.sampled_from(["seed", "duration_s", "name", "vehicles", section]))] = draw(values)
    return data


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzzed_scenarios_load_or_raise_config_error(data):
    """Every mutation of a valid scenario is either a valid configuration or the package's own error."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            sc = build.check(config.from_dict(data))
        except ConfigError as exc:
            assert str(exc) and "\n" not in str(exc)
            return
    assert isinstance(sc, config.Scenario)
    assert config.from_dict(config.to_dict(sc)) == sc  # what loads also round-trips


@pytest.mark.parametrize(("overrides", "match"), [
    (["initial.xi=[1.0,0,0.5,0,0.5,0]"], r"initial.xi: z \(1.0\) breaks eq. \(19\) at k = 0"),
    (["sensors.dropout_probability=1.0"], r"sensors.dropout_probability \(1.0\) must be in \[0, 1\)"),
    (["translational.qp_settings=3"], r"translational.qp_settings \(3\) must be a table"),
    (["translational.qp_settings={eps=[1]}"], r"translational.qp_settings.eps"),
    (["duration_s=nan"], r"duration_s \(nan\) must be finite"),
    (["rates.plant_substeps=0"], r"rates.plant_substeps \(0\) must be >= 1"),
    (["target.segments=[{start_s=5.0},{start_s=1.0}]"],
     r"target.segments\[1\].start_s \(1.0\) is before target.segments\[0\].start_s \(5.0\)"),
    (["target.segments=[{start_s=1.0,accel=[1,1]}]"], r"unknown key target.segments\[0\].accel"),
])
def test_more_rules_name_the_key(overrides, match):
    with pytest.raises(ConfigError, match=match):
        build.load("paper-nominal", overrides)


def test_lemma1_warning_names_the_key():
    # the bundled scenarios say in their description why they break Lemma 1; a scenario that does not is warned
    with pytest.warns(LemmaWarning, match=r"guidance.dz0_m \(2.8\) is below L_C \(3 m\)"):
        build.load("paper-nominal", ['description="mine"'])
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        build.load("paper-nominal", ["guidance.z0_mode=lemma1"])  # Lemma 1 holds: no warning


def test_sensor_dropouts_hold_the_last_fix():
    res = simulate(config.load("paper-nominal", ["duration_s=30", "sensors.dropout_probability=0.2"]), progress=False)
    s = summarise(res)
    exo = res.exo
    missing = np.isnan(exo.uav_error[:, 0])
    held = res.vehicles["proposed"].guidance[:, GUIDANCE_COLUMNS.index("held")] > 0.5
    np.testing.assert_array_equal(held, missing)
    assert 0.1 < missing.mean() < 0.3 and s["vehicles"]["proposed"]["sensor_holds"] == missing.sum()
    assert s["complete"] and s["vehicles"]["proposed"]["fov_retention"] == 1.0
    g = res.vehicles["proposed"].guidance
    i = int(np.flatnonzero(missing & (np.arange(missing.size) > 0))[0])
    assert g[i, GUIDANCE_COLUMNS.index("z_hat")] == g[i - 1, GUIDANCE_COLUMNS.index("z_hat")] or missing[i - 1]
    assert np.all(np.isfinite(g[:, 1:]))


def test_infeasible_qps_are_slackened_and_counted():
    """Euler (C B = 0) and a start below eq. (19): the first QP row cannot hold; the run goes on."""
    sc = config.load("paper-nominal", ["duration_s=10", *LOW_START, "translational.discretization=euler"])
    s = summarise(simulate(sc, progress=False))
    q1 = s["vehicles"]["proposed"]
    assert q1["qp_softened"] > 0 and q1["qp_failures"] == 0
    assert s["complete"] and q1["gamma_min"] < 0 < q1["fov_retention"]


def test_ctrl_c_keeps_partial_results(tmp_path):
    """SIGINT mid-run: exit 130, the partial time series and a summary saying so. A SIGINT that lands in
    the set-up (a loaded machine) must end cleanly too; then it is tried again, later."""
    for attempt, delay in enumerate((4.0, 8.0, 16.0)):
        out = tmp_path / f"run{attempt}"
        proc = subprocess.Popen([sys.executable, "-m", "gmt_mpc.cli", "run", "--out", str(out), "--no-plots",
                                 "--quiet", "--set", "duration_s=3000", "--set", "rates.plant_substeps=20"],
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        assert proc.poll() is None, "the run ended before the interrupt"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        assert "interrupted" in err and "Traceback" not in err
        if (out / "summary.json").exists():
            break
        assert "before any result was computed" in err  # interrupted during the set-up: nothing written
    else:
        pytest.fail("every interrupt landed before the closed loop started")
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["complete"] is False
    assert 0 < s["simulated_s"] < 3000
    rows = (out / "timeseries.csv").read_text().count("\n") - 1
    assert rows == math.ceil(s["simulated_s"] * 10) or rows == round(s["simulated_s"] * 10)
