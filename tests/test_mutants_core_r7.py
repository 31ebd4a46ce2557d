"""Behaviours of guidance, control, metrics, output, config and mpc that their mutation runs of round seven
(tools/mutation.py, mutmut 3.10) found untested. Each test states the behaviour independently of the code: a
hand-derived value, a property, or the exact message a user reads."""

import math
import os
import re
import sys
import warnings

import numpy as np
import pytest

import gmt_mpc
from gmt_mpc import ErrorModel, LinearMPC, build, config, metrics
from gmt_mpc import guidance as gd
from gmt_mpc.control import FeedbackLinearisation, attitude_step
from gmt_mpc.errors import LemmaWarning
from gmt_mpc.models import quadrotor as qm
from gmt_mpc.nmpc import Outcome
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, SimResult, VehicleLog

# --- guidance ---------------------------------------------------------------------------------------------

_PACKAGE = os.path.dirname(os.path.abspath(gmt_mpc.__file__)) + os.sep


def _outside_package(frame):
    """The innermost frame, from ``frame`` outwards, whose code is not in gmt_mpc's folder."""
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE):
        frame = frame.f_back
    return frame


@pytest.fixture
def warn_targets(monkeypatch):
    """Records, for each ``warnings.warn`` call, whether its ``stacklevel`` names the first frame outside the
    package (the user's call), as guidance's docstring promises; the warning itself is not issued."""
    seen = []

    def spy(message, category=None, stacklevel=1, **kwargs):
        target = sys._getframe(stacklevel)  # stacklevel 1 is warn's caller, sys._getframe(1) here
        seen.append((str(message), category, target is _outside_package(sys._getframe(1))))

    monkeypatch.setattr(warnings, "warn", spy)
    return seen


def test_the_lemma1_warning_points_at_the_first_frame_outside_the_package(warn_targets):
    L_C = gd.critical_region(2.0, gd.ErrorBounds())
    gd.z0_offset(0.0, 2.8, L_C)  # called from here
    nominal = config.load("paper-nominal")
    build.z0_above_target_m(nominal, warn=True)  # through build (in the package): still here
    assert [(c, at_user) for _, c, at_user in warn_targets] == [(LemmaWarning, True), (LemmaWarning, True)]


def test_the_lemma1_warning_says_how_to_silence_it_and_each_way_works():
    L_C = gd.critical_region(2.0, gd.ErrorBounds())
    with pytest.warns(LemmaWarning) as record:
        gd.z0_offset(0.0, 2.8, L_C, name="guidance.dz0_m")
    (message,) = [str(w.message) for w in record]
    assert message == (
        "guidance.dz0_m (2.8) is below L_C (3 m): z_0 breaks Lemma 1 (z_0 >= L_C + z_mt); the sufficient "
        "condition of Lemma 3 is then not guaranteed. To silence it: say why in the scenario's description "
        "(mention 'Lemma 1'), or set guidance.z0_mode = \"lemma1\", or "
        "warnings.filterwarnings(\"ignore\", category=gmt_mpc.errors.LemmaWarning)")
    # each of the three ways, read from the message, silences build.check's warning
    mention = re.search(r"\(mention '([^']+)'\)", message).group(1)
    key, value = re.search(r"or set (\S+) = \"(\w+)\", or", message).groups()
    code = re.search(r", or (warnings\.filterwarnings\(.*\))$", message).group(1)
    nominal = config.load("paper-nominal")
    loud = config.load("paper-nominal", ["description=no reason given"])
    with pytest.warns(LemmaWarning):
        build.check(loud)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        build.check(config.load("paper-nominal", [f"description=breaks {mention} on purpose"]))
        build.check(config.load("paper-nominal", ["description=no reason given", f"{key}={value}"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        exec(code, {"warnings": warnings, "gmt_mpc": gmt_mpc})  # the filter it gives, put first
        build.check(loud)
    assert nominal.guidance.z0_mode != value  # the bundled scenario is in the mode the advice changes


def test_the_reference_filter_refuses_a_state_of_the_wrong_length():
    f = gd.ReferenceFilter(0.9, 0.1, order=3)
    assert len(f.advance([0.0, 0.0, 0.0], 1.0)) == 3
    for wrong in ([0.0, 0.0], [0.0, 0.0, 0.0, 0.0]):
        with pytest.raises(ValueError, match=r"zip\(\) argument 2 is (shorter|longer) than argument 1"):
            f.advance(wrong, 1.0)


# --- control ----------------------------------------------------------------------------------------------


def test_a_free_fall_demand_beyond_the_vertical_gives_a_quarter_turn_not_the_tilt_limit():
    """In free fall (a_z = -g) a horizontal demand needs the thrust horizontal: phi_r or theta_r = -pi/2 exactly
    (eq. 54, asin(-1)); with tilt limits above pi/2 (allowed: the rule is > 0) nothing clips it. The sine's
    quotient rounds to just below -1 for some headings: asin would give NaN there, and the clip to [-1, 1] keeps
    it -pi/2 (asin's slope at -1 is infinite: a rounding of 1e-16 in the sine moves the angle by 2e-8)."""
    params = qm.QuadrotorParams(attitude_limits=(2.0, 2.0, math.pi))
    fl = FeedbackLinearisation(params)
    r = 50.0
    for psi in np.linspace(-3.0, 3.0, 61):
        # a_des against the body's y axis (phi) and against its x axis (theta), heading psi
        phi_r = float(fl.attitude_reference([-r * math.sin(psi), r * math.cos(psi), -params.g], psi)[0])
        theta_r = float(fl.attitude_reference([-r * math.cos(psi), -r * math.sin(psi), -params.g], psi)[1])
        assert phi_r == pytest.approx(-math.pi / 2, abs=1e-7), psi
        assert theta_r == pytest.approx(-math.pi / 2, abs=1e-7), psi


def test_the_control_functions_errors_name_them():
    """CasADi's error for a wrong call names the Function: each is named after what it computes."""
    params = qm.QuadrotorParams()
    fl = FeedbackLinearisation(params)
    step = attitude_step(params, LinearMPC(ErrorModel(0.01, "exact"), P=20, N=5, Q=[1e4, 10.0, 1e3], R=0.1))
    for fn, name in ((fl.attitude_inputs, "fl_attitude"), (fl.thrust, "fl_thrust"),
                     (fl.attitude_reference, "fl_reference"), (fl.motors, "mixing_inverse"),
                     (step, "attitude_step")):
        with pytest.raises(RuntimeError, match=rf"^Error in Function::call for '{name}' \[SXFunction\]"):
            fn(*[0.0] * (fn.n_in() + 1))


# --- metrics ----------------------------------------------------------------------------------------------


def _known_log(control=None, guidance=None, n_c=8, n_g=8):
    """A vehicle log of zeros with the given columns (name: values); nlp_status NONE unless given."""
    c = np.zeros((n_c, len(CONTROL_COLUMNS)))
    g = np.zeros((n_g, len(GUIDANCE_COLUMNS)))
    g[:, GUIDANCE_COLUMNS.index("nlp_status")] = Outcome.NONE
    for table, columns, values in ((c, CONTROL_COLUMNS, control or {}), (g, GUIDANCE_COLUMNS, guidance or {})):
        for name, column in values.items():
            table[:, columns.index(name)] = column
    return VehicleLog(c, g)


def _percentile(values, q):
    """numpy's default (linear) percentile by hand: interpolate the sorted values at index q / 100 (n - 1)."""
    s = sorted(values)
    i = q / 100 * (len(s) - 1)
    lo = math.floor(i)
    return s[lo] + (i - lo) * (s[min(lo + 1, len(s) - 1)] - s[lo])


NLP_STATUS = [Outcome.NONE, Outcome.OK, Outcome.RECOVERED, Outcome.LATE, Outcome.FAILED, Outcome.FAILED,
              Outcome.LATE_SAFE, Outcome.FAILED_SAFE]
NLP_US = [0.0, 100.0, 400.0, 5000.0, 300.0, 6000.0, 200.0, 150.0]  # the vehicle without an NLP logs 0
NLP_ITER = [0, 5, 12, 40, 30, 50, 25, 6]


def test_the_footprint_margin_altitude_above_z0_and_nlp_figures_of_a_known_log():
    log = _known_log(
        control={"c_x": [0.2, -0.5, 1.4, 0.0, 0.3, -0.9, 0.1, 0.6], "c_y": [0.1, 0.7, 0.2, -1.1, 0.0, 0.4, -0.2, 0.3]},
        guidance={"z_hat": [5.0, 4.5, 6.25, 3.5, 4.0, 4.0, 5.0, 3.0], "z_0": [3.0] * 8,
                  "nlp_status": NLP_STATUS, "nlp_us": NLP_US, "nlp_iter": NLP_ITER})
    s = metrics.vehicle_summary(log, np.arange(8) * 0.01)
    assert s["footprint_margin_min"] == pytest.approx(1.0 - 1.4, abs=1e-15)  # step 2: c_x = 1.4, outside
    above = [2.0, 1.5, 3.25, 0.5, 1.0, 1.0, 2.0, 0.0]
    assert s["z_above_z0_mean"] == sum(above) / 8 == 1.40625
    assert s["z_above_z0_max"] == 3.25
    # every step with an NLP (status >= OK: 7 of the 8) counts, whatever its outcome
    assert s["nlp_solves"] == 7
    solved_us = NLP_US[1:]  # sorted: 100 150 200 300 400 5000 6000; iterations 5 6 12 25 30 40 50
    assert s["nlp_solve_us"] == {"median": 300.0, "p95": pytest.approx(_percentile(solved_us, 95), rel=1e-12),
                                 "p99": pytest.approx(_percentile(solved_us, 99), rel=1e-12), "max": 6000.0}
    assert _percentile(solved_us, 95) == pytest.approx(5700.0) and _percentile(solved_us, 99) == pytest.approx(5940.0)
    assert s["nlp_iterations"] == {"median": 25.0, "max": 50}
    assert s["nlp_failures"] == 3  # FAILED twice, FAILED_SAFE
    assert s["nlp_deadline_misses"] == 2  # LATE, LATE_SAFE
    assert s["nlp_recovered"] == 1
    assert s["nlp_safe_inputs"] == 2  # LATE_SAFE, FAILED_SAFE


def test_the_footprint_margin_is_floored_and_a_log_without_rows_gives_none():
    log = _known_log(control={"c_x": [0.0, 40.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]})  # 40 half-sides out: 1 - 40
    assert metrics.vehicle_summary(log, np.arange(8) * 0.01)["footprint_margin_min"] == metrics.MARGIN_FLOOR == -10.0
    s = metrics.vehicle_summary(_known_log(n_c=0, n_g=0), np.zeros(0))
    assert s["footprint_margin_min"] is None
    assert (s["z_above_z0_mean"], s["z_above_z0_max"], s["nlp_solves"]) == (None, None, 0)
    assert s["nlp_solve_us"] == {"median": None, "p95": None, "p99": None, "max": None}
    assert s["nlp_iterations"] == {"median": None, "max": None}


def test_true_errors_by_hand():
    log = _known_log(control={"x": [1.0, 2.0, -1.0, 0.5], "y": [0.0, -3.0, 1.0, 2.0]}, n_c=4)
    target = np.array([[0.5, 0.0], [1.0, 0.5], [1.0, 1.0], [0.5, 1.0]])
    ex, ey = [0.5, 1.0, -2.0, 0.0], [0.0, -3.5, 0.0, 1.0]
    rms = math.sqrt(sum(a * a + b * b for a, b in zip(ex, ey, strict=True)) / 4)
    assert metrics.true_errors(log, target) == {"max_abs_ex_true": 2.0, "max_abs_ey_true": 3.5,
                                                 "rms_exy_true": pytest.approx(rms, rel=1e-15)}
    assert metrics.true_errors(_known_log(n_c=0), np.zeros((0, 2))) == {
        "max_abs_ex_true": None, "max_abs_ey_true": None, "rms_exy_true": None}


class _Exo:
    """The two sequences summarise reads, on a 100 Hz control grid: times and the target's true state."""

    n_c = 32

    @staticmethod
    def t_at(steps):
        return np.asarray(steps) * 0.01

    @staticmethod
    def target_at(steps):
        out = np.zeros((len(steps), 6))
        out[:, 2], out[:, 4] = 1.0, -2.0  # x = 1, y = -2
        return out


def test_summarise_a_known_result():
    """The run-level fields from a hand-made result: 16 control steps, every 2nd logged, no wall time."""
    sc = config.load("paper-nominal")
    log = _known_log(control={"in_view": [1, 1, 0, 1, 1, 1, 1, 1], "x": [1.0] * 8, "y": [-2.0] * 7 + [1.0]})
    result = SimResult(scenario=sc, exo=_Exo(), vehicles={"proposed": log}, steps=16, sim_wall_s=0.0,
                       notes=["a note"], engine="compiled", log_stride=2, python_qp_steps=3, compiled_c=True)
    s = metrics.summarise(result)
    assert s["simulated_s"] == 0.16 and s["complete"] is False
    assert s["notes"] == ["a note"] and s["realtime_factor"] is None  # no wall time: no factor
    assert (s["engine"], s["python_qp_steps"], s["compiled_c"]) == ("compiled", 3, True)
    assert s["control_log_hz"] == 50.0  # 100 Hz, every 2nd step kept
    v = s["vehicles"]["proposed"]
    assert v["first_loss_s"] == 0.04  # logged row 2 is control step 4
    assert (v["max_abs_ex_true"], v["max_abs_ey_true"]) == (0.0, 3.0)
