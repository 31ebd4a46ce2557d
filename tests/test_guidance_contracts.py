"""guidance.py's documented contracts: hand values, the defaults, the warning's boundary, and errors that name
the parameter."""

import math
import warnings

import pytest

from gmt_mpc import guidance
from gmt_mpc.errors import LemmaWarning, ParameterError, ParameterTypeError


def test_loss_margin_by_hand():
    """Table 3's bounds: Delta_z = 0.1 + 0.1, Delta_x-y = max(0.1 + 0.1, 0.15 + 0.15) = 0.3: 2 * 0.2 + 4 * 0.3."""
    assert guidance.loss_margin(guidance.ErrorBounds()) == pytest.approx(1.6, rel=1e-15)
    b = guidance.ErrorBounds(uav=(0.0, 0.0, 0.5), mt=(0.0, 0.0, 0.0))
    assert guidance.loss_margin(b) == pytest.approx(1.0, rel=1e-15)  # only the altitude term: 2 * 0.5
    b = guidance.ErrorBounds(uav=(0.25, 0.0, 0.0), mt=(0.0, 0.0, 0.0))
    assert guidance.loss_margin(b) == pytest.approx(1.0, rel=1e-15)  # only the horizontal term: 4 * 0.25


def test_lemma1_warning_only_below_l_c():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert guidance.z0_offset(1.0, 3.0, 3.0) == 4.0  # dz0 = L_C holds Lemma 1: no warning
    with pytest.warns(LemmaWarning, match=r"^dz0 \(2.8\) is below L_C \(3 m\): z_0 breaks Lemma 1 .*the sufficient "
                                          r"condition of Lemma 3 is then not guaranteed\."):
        guidance.z0_offset(1.0, 2.8, 3.0)


@pytest.mark.parametrize(("call", "name"), [
    (lambda: guidance.critical_region(0.0, guidance.ErrorBounds()), "epsilon"),
    (lambda: guidance.critical_region(math.nan, guidance.ErrorBounds()), "epsilon"),
    (lambda: guidance.z0_lemma1(0.0, 3.0, margin=-0.1), "margin"),
    (lambda: guidance.ReferenceFilter("0.7", 0.1), "alpha"),
    (lambda: guidance.ReferenceFilter(0.0, 0.1), "alpha"),
    (lambda: guidance.ReferenceFilter(1.0, 0.1), "alpha"),
    (lambda: guidance.ReferenceFilter(0.7, 0.0), "Ts"),
    (lambda: guidance.ReferenceFilter(0.7, 0.1, order=1), "order"),
    (lambda: guidance.ReferenceFilter(0.7, 0.1, initial=math.inf), "initial"),
    (lambda: guidance.ErrorBounds(uav=(0.1, 0.1)), "ErrorBounds.uav"),
    (lambda: guidance.ErrorBounds(mt=(0.1, -0.1, 0.1)), "ErrorBounds.mt.y"),
])
def test_bad_input_names_the_parameter(call, name):
    with pytest.raises((ParameterError, ParameterTypeError)) as err:
        call()
    assert str(err.value).startswith(f"{name} ")


def test_reference_filter_defaults():
    """Starts at rest at 0, with three stages: its second derivative does not see the current input."""
    f = guidance.ReferenceFilter(0.7, 0.1)
    assert f.order == 3 and list(f.x) == [0.0, 0.0, 0.0]
    assert f.update(0.0) == (0.0, 0.0, 0.0)
    x = [0.3, 0.2, 0.1]
    assert f.derivatives(x, 5.0)[2] == f.derivatives(x, -5.0)[2]
