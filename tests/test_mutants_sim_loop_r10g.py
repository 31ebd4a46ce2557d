"""sim-loop round ten G: the control-rate sequences of ``gmt_mpc.sim.exogenous`` block by block.

The target's vertical acceleration on curved terrain includes the planar acceleration (a second method: the
central difference of the target's vertical speed), the disturbance scale multiplies the translational
channels only (the channels computed by hand from §5's formula), a source keeps at most two blocks alive
(``_control_source``'s docstring: "at most two blocks in memory"), and a fix is lost exactly when its draw
is below ``dropout_probability`` (the generator's draws reproduced in the documented order).
"""

import gc
import math
import weakref
from dataclasses import replace

import numpy as np

from gmt_mpc import config
from gmt_mpc.sim import exogenous


def test_vertical_acceleration_on_hills_is_the_derivative_of_the_vertical_speed():
    """az = d(dz)/dt, dz = grad(h) . v: on hills with the target accelerating, az holds grad(h) . a as well as
    v' Hess(h) v. Central differences of the dz column (its own computation needs no acceleration) over
    control steps inside segments of constant acceleration (no switch within a step either side)."""
    sc = config.load("constrained", ["duration_s=40"])
    h = 1.0 / sc.rates.control_hz
    src = exogenous._ControlSource(sc, round(sc.duration_s * sc.rates.control_hz))
    blk = src.block(0)
    dz, az, accel = blk.target[:, 1], blk.target_accel[:, 2], blk.target_accel[:, :2]
    ks = np.concatenate([np.arange(50, 350, 7), np.arange(1520, 1680, 3), np.arange(3020, 3280, 5)])
    assert np.all(np.abs(accel[ks]).max(axis=1) > 1.0)  # the target accelerates at every step checked
    fd = (dz[ks + 1] - dz[ks - 1]) / (2 * h)
    # |d^3 z / dt^3| h^2 / 6 is below 1e-4 here (speeds < 20 m/s, 1 m hills of 50 m wavelength)
    np.testing.assert_allclose(az[ks], fd, rtol=0, atol=2e-3)
    assert np.abs(fd).max() > 0.05  # not a flat stretch: the check has something to see


def test_translational_scale_multiplies_z_x_y_only():
    """w_i(t) = s_i * A_i * u(t - start_i) * wave_i(omega_i t), s = translational_scale on z, x, y, 1 on the
    rotational channels; evaluated with math.sin/cos at sample steps."""
    scale = 2.5
    sc = config.load("constrained", ["duration_s=100", f"disturbance.translational_scale={scale}"])
    n_c = round(sc.duration_s * sc.rates.control_hz)
    w = exogenous._ControlSource(sc, n_c).block(0).w
    h = 1.0 / sc.rates.control_hz
    names = ("z", "x", "y", "phi", "theta", "psi")
    for k in range(0, n_c, 977):
        t = k * h
        for i, name in enumerate(names):
            ch = getattr(sc.disturbance, name)
            wave = math.sin if ch.wave == "sin" else math.cos
            want = (scale if i < 3 else 1.0) * ch.amplitude * (t >= ch.start_s) * wave(ch.omega_rad_s * t)
            assert math.isclose(w[k, i], want, rel_tol=1e-12, abs_tol=1e-12), (k, name, w[k, i], want)
    assert np.all(np.abs(w[-1]) > 0)  # every channel has started by the end


def test_a_source_keeps_at_most_two_blocks_alive():
    """Three blocks asked for in turn: the first one's arrays are freed once the third is computed."""
    sc = config.load("constrained", ["duration_s=700"])
    src = exogenous._ControlSource(sc, round(sc.duration_s * sc.rates.control_hz))
    assert src.blocks == 3
    first = [weakref.ref(a) for a in (src.block(0).target, src.block(0).w)]
    src.block(1)
    gc.collect()
    assert all(r() is not None for r in first)  # two blocks: both kept
    src.block(2)
    gc.collect()
    assert all(r() is None for r in first)
    np.testing.assert_array_equal(src.block(0).target[0], src.block(0).target[0])  # recomputed on demand


def test_a_fix_is_lost_exactly_when_its_draw_is_below_the_dropout_probability():
    """The documented order of draws from ``default_rng(seed)``: uav errors, mt errors (uniform, (n_g, 3)
    each), then one uniform draw per guidance step for the dropouts. With the probability set to one of those
    draws, that step keeps its fix (u < p is false at u = p: the loss probability is exactly p)."""
    base = config.load("paper-nominal", ["duration_s=3"])
    sens = base.sensors
    n_c = round(base.duration_s * base.rates.control_hz)
    n_g = -(-n_c // base.rates.steps_per_guidance)
    rng = np.random.default_rng(base.seed)
    uav = rng.uniform(-np.array(sens.uav_error_m), np.array(sens.uav_error_m), size=(n_g, 3))
    mt = rng.uniform(-np.array(sens.mt_error_m), np.array(sens.mt_error_m), size=(n_g, 3))
    u = rng.random(n_g)
    j = int(np.argsort(u)[n_g // 2])  # the median draw: some steps below it, some above
    p = float(u[j])
    sc = replace(base, sensors=replace(sens, dropout_probability=p))
    sc.validate()
    exo = exogenous.generate(sc)
    lost = u < p
    assert not lost[j] and 0 < lost.sum() < n_g
    for got, drawn in ((exo.uav_error, uav), (exo.mt_error, mt)):
        np.testing.assert_array_equal(np.isnan(got).all(axis=1), lost)
        assert not np.isnan(got[~lost]).any()
        np.testing.assert_array_equal(got[~lost], drawn[~lost])
