"""Guidance (§3) with Table 3's numbers, Lemma 3 as a property, and the reference filter."""

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc import guidance as gd
from gmt_mpc.errors import LemmaWarning

TABLE3 = gd.ErrorBounds(uav=(0.10, 0.15, 0.10), mt=(0.10, 0.15, 0.10))
EPS = 2.0


def test_table3_regions():
    assert TABLE3.delta_xy == pytest.approx(0.30)  # Table 3: Delta_x-y = 30 cm
    assert TABLE3.delta_z == pytest.approx(0.20)  # Table 3: Delta_z = 20 cm
    assert gd.critical_region(EPS, TABLE3) == pytest.approx(3.0)  # 2 + 2 (0.2 + 0.3)


def test_table3_initial_condition():
    L_C = gd.critical_region(EPS, TABLE3)
    with pytest.warns(LemmaWarning, match=r"^dz0 \(2.8\) is below L_C \(3 m\): z_0 breaks Lemma 1"):
        z0 = gd.z0_offset(0.0, 2.8, L_C)
    assert z0 == pytest.approx(2.8)
    # xi(0) = [200 0 50 0 50 0] cm: z = 2 m, x = y = 0.5 m, target at the origin
    z_r = gd.z_reference(0.5, 0.5, z0)
    assert z_r == pytest.approx(3.8)
    e_z = 2.0 - z_r
    assert e_z == pytest.approx(-1.8)
    assert gd.gamma(e_z, EPS) == pytest.approx(0.2)  # eq. (19) holds at k = 0
    assert gd.lam(e_z, 0.5, 0.5, EPS) == pytest.approx(-0.8)
    assert gd.z_reference(0.5, 0.5, z0, adjust=False) == z0  # eq. (29)


def test_lemma1_z0_and_no_warning_when_it_holds(recwarn):
    L_C = gd.critical_region(EPS, TABLE3)
    assert gd.z0_lemma1(1.5, L_C) == pytest.approx(4.5)
    assert gd.z0_lemma1(1.5, L_C, margin=0.5) == pytest.approx(5.0)
    gd.z0_offset(1.5, 3.2, L_C)
    assert gd.z0_offset(1.5, 2.8, L_C, warn=False) == pytest.approx(4.3)
    assert not [w for w in recwarn if issubclass(w.category, LemmaWarning)]


def test_lemma1_warning_reports_the_given_name():
    """One check and one message; a scenario passes its key (build.check relies on this)."""
    with pytest.warns(LemmaWarning, match=r"^guidance.dz0_m \(2.8\) is below L_C \(3 m\)") as record:
        gd.z0_offset(0.0, 2.8, 3.0, name="guidance.dz0_m")
    assert len(record) == 1
    with pytest.raises(g.ParameterError, match=r"guidance\.dz0_m"):
        gd.z0_offset(0.0, float("nan"), 3.0, name="guidance.dz0_m")


def test_trusted_region_and_footprint():
    assert gd.trusted_region(5.0, 3.0) == 2.0
    assert gd.trusted_region(2.0, 3.0) == 0.0
    assert gd.footprint_side(5.0, 3.0, 3.0) == 5.0  # eq. (12) = z_hat - z_mt when z_0 = L_C + z_mt


coord = st.floats(-20, 20)
unit = st.floats(-1, 1)


def _measure(uav, mt, noise):
    """True positions plus errors drawn inside Table 3's bounds (noise in [-1, 1] per axis)."""
    nu = np.array(noise[:3]) * np.array(TABLE3.uav)
    nm = np.array(noise[3:]) * np.array(TABLE3.mt)
    return np.array(uav[:2]) + nu[:2], nu[2], np.array(mt) + nm


@given(mt=st.tuples(coord, coord, st.floats(-2, 2)), rel=st.tuples(st.floats(-6, 6), st.floats(-6, 6)),
       noise=st.tuples(*[unit] * 6), margin=st.floats(0, 2), eps=st.floats(0.1, 3),
       gamma_target=st.floats(-0.2, 5.0))
def test_lemma3_true_target_inside_half_footprint(mt, rel, noise, margin, eps, gamma_target):
    """gamma > 0 with errors inside their bounds  =>  max(|x - x_mt|, |y - y_mt|) < L_FOV / 2."""
    uav_xy = np.array(mt[:2]) + np.array(rel)
    xy_hat, _, mt_hat = _measure((*uav_xy, 0.0), mt, noise)
    e_x, e_y = xy_hat - mt_hat[:2]
    L_C = gd.critical_region(eps, TABLE3)
    z0 = gd.z0_lemma1(mt_hat[2], L_C, margin)
    z_r = gd.z_reference(e_x, e_y, z0)
    z_hat = z_r - eps + gamma_target  # the altitude the loop reached
    assume(gd.gamma(z_hat - z_r, eps) > 0)
    half = gd.footprint_side(z_hat, z0, L_C) / 2
    assert max(abs(uav_xy[0] - mt[0]), abs(uav_xy[1] - mt[1])) < half


@given(mt=st.tuples(coord, coord), rel=st.tuples(st.floats(-15, 15), st.floats(-15, 15)),
       noise=st.tuples(*[unit] * 6), above=st.floats(0, 5), z0=st.floats(3, 10), eps=st.floats(0.1, 3))
def test_lemma4_rigorous_loss_condition(mt, rel, noise, above, z0, eps):
    """lambda < -(2 Delta_z + 4 Delta_x-y) (z_r = z_0, z_hat >= z_0)  =>  target outside the L_FOV square."""
    uav_xy = np.array(mt) + np.array(rel)
    xy_hat, _, mt_hat = _measure((*uav_xy, 0.0), (*mt, 0.0), noise)
    e_x, e_y = xy_hat - mt_hat[:2]
    z_hat = z0 + above
    lam = gd.lam(z_hat - gd.z_reference(e_x, e_y, z0, adjust=False), e_x, e_y, eps)
    assume(lam < -gd.loss_margin(TABLE3))
    half = gd.footprint_side(z_hat, z0, gd.critical_region(eps, TABLE3)) / 2
    assert min(abs(uav_xy[0] - mt[0]), abs(uav_xy[1] - mt[1])) > half


def test_lemma4_as_printed_is_not_sufficient():
    """lambda < 0 alone does not lose the target: a counterexample within Table 3's bounds."""
    eps, z0, z_hat = 2.0, 3.0, 3.0
    true_offset = 0.9  # |x - x_mt| = |y - y_mt| = 0.9 m, inside L_FOV / 2 = 1.5 m
    e = true_offset + 0.2  # measured error pushed out by the errors (|d_uav| + |d_mt| <= 0.2 / 0.3 m)
    lam = gd.lam(z_hat - z0, e, e, eps)
    assert lam < 0
    assert true_offset < gd.footprint_side(z_hat, z0, gd.critical_region(eps, TABLE3)) / 2


@pytest.mark.parametrize(("call", "match"), [
    (lambda: gd.critical_region(0.0, TABLE3), "epsilon"),
    (lambda: gd.critical_region(-1.0, TABLE3), "epsilon"),
    (lambda: gd.ErrorBounds(uav=(0.1, -0.1, 0.1)), r"ErrorBounds.uav.y"),
    (lambda: gd.ErrorBounds(mt=(0.1, 0.1)), "ErrorBounds.mt"),
    (lambda: gd.ReferenceFilter(1.0, 0.1), "alpha"),
    (lambda: gd.ReferenceFilter(0.5, 0.0), "Ts"),
    (lambda: gd.ReferenceFilter(0.5, 0.1, order=1), "order"),
    (lambda: gd.z0_lemma1(0.0, 3.0, margin=-1), "margin"),
])
def test_bad_guidance_input(call, match):
    with pytest.raises(g.ParameterError, match=match):
        call()


@pytest.mark.parametrize("order", [2, 3])
def test_reference_filter_against_continuous_cascade(order):
    """The filter's output and derivatives equal those of the continuous cascade, by hand-built matrices."""
    alpha, Ts = 0.9, 0.1
    f = gd.ReferenceFilter(alpha, Ts, initial=1.0, order=order)
    a = -math.log(alpha) / Ts
    Ac = -a * np.eye(order) + a * np.eye(order, k=-1)
    Bc = np.zeros(order)
    Bc[0] = a
    M = np.zeros((order + 1, order + 1))
    M[:order, :order], M[:order, order] = Ac, Bc
    Phi = scipy.linalg.expm(M * Ts)
    x = np.ones(order)
    rng = np.random.default_rng(3)
    for _ in range(50):
        r = rng.uniform(0, 5)
        z, dz, ddz = f.update(r)
        xdot = Ac @ x + Bc * r
        assert z == pytest.approx(x[-1], abs=1e-12)
        assert dz == pytest.approx(xdot[-1], abs=1e-12)
        assert ddz == pytest.approx((Ac @ xdot)[-1], abs=1e-10)  # r held: d2x_n = (Ac dx)_n
        x = Phi[:order, :order] @ x + Phi[:order, order] * r
    assert f.alpha == alpha


def test_reference_filter_first_stage_is_the_papers_filter():
    """One stage with the input held is w(k) = alpha w(k-1) + (1 - alpha) r (Camacho & Bordons)."""
    f = gd.ReferenceFilter(0.3, 0.1, initial=0.0, order=2)
    x1 = f.x[0]
    f.update(1.0)
    assert f.x[0] == pytest.approx(0.3 * x1 + 0.7 * 1.0, abs=1e-14)


def test_reference_filter_converges_to_a_step_with_unit_gain():
    f = gd.ReferenceFilter(0.9, 0.1, initial=0.0)
    for _ in range(1000):
        z, dz, ddz = f.update(2.0)
    assert (z, dz, ddz) == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
