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
from gmt_mpc import ErrorModel, LinearMPC, build, config
from gmt_mpc import guidance as gd
from gmt_mpc.control import FeedbackLinearisation, attitude_step
from gmt_mpc.errors import LemmaWarning
from gmt_mpc.models import quadrotor as qm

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
