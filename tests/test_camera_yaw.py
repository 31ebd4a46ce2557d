"""The camera footprint in the yawed body frame (sim/camera.py) against scipy's rotation of the offset."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gmt_mpc import config
from gmt_mpc.models import quadrotor as qm
from gmt_mpc.sim import camera

FOV = (60.0, 90.0)  # different angles, so that swapping the axes shows
TAN = [math.tan(math.radians(a) / 2) for a in FOV]


def view(x, target):
    return np.array(camera.footprint(config.Camera(fov_deg=FOV))(x, target)).ravel()


def state(z, x, y, psi, phi=0.0, theta=0.0):
    s = np.zeros(12)
    s[[qm.Z, qm.X, qm.Y, qm.PSI, qm.PHI, qm.THETA]] = z, x, y, psi, phi, theta
    return s


def test_yawed_by_a_quarter_turn_by_hand():
    """psi = pi/2: body x is earth y and body y is earth -x. A target 1 m along earth +x is at body y = -1."""
    out = view(state(3.0, 0.0, 0.0, math.pi / 2), [1.0, 0.0, 0.0])
    assert out[1] == pytest.approx(0.0, abs=1e-15)
    assert out[2] == pytest.approx(-1.0 / (3.0 * TAN[1]), rel=1e-12)
    out = view(state(3.0, 0.0, 0.0, math.pi / 2), [0.0, 1.0, 0.0])
    assert out[1] == pytest.approx(1.0 / (3.0 * TAN[0]), rel=1e-12)
    assert out[2] == pytest.approx(0.0, abs=1e-15)


@given(psi=st.floats(-math.pi, math.pi), dx=st.floats(-5, 5), dy=st.floats(-5, 5), h=st.floats(0.5, 20),
       z_mt=st.floats(-2, 2), x0=st.floats(-50, 50), y0=st.floats(-50, 50),
       tilt=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)))
def test_image_coordinates_are_the_offset_in_the_yawed_frame(psi, dx, dy, h, z_mt, x0, y0, tilt):
    """c = R_z(psi)^T (target - uav) / (h tan(fov/2)), whatever the roll and pitch (gimbal-stabilised)."""
    out = view(state(z_mt + h, x0, y0, psi, *tilt), [x0 + dx, y0 + dy, z_mt])
    body = Rotation.from_euler("z", psi).inv().apply([dx, dy, 0.0])
    c = body[:2] / (h * np.array(TAN))
    np.testing.assert_allclose(out[1:], c, rtol=1e-9, atol=1e-9)
    margin = np.abs(np.abs(c) - 1.0).min()
    if margin > 1e-9:
        assert out[0] == float(np.all(np.abs(c) <= 1.0))


def test_edges_of_the_yawed_footprint():
    """At psi = pi/2 the long half-side (h tan 45 = 3 m) lies along earth x, the short one along earth y."""
    x = state(3.0, 0.0, 0.0, math.pi / 2)
    short = 3.0 * TAN[0]
    assert view(x, [2.99, 0.0, 0.0])[0] == 1 and view(x, [3.01, 0.0, 0.0])[0] == 0
    assert view(x, [-2.99, 0.0, 0.0])[0] == 1 and view(x, [-3.01, 0.0, 0.0])[0] == 0
    assert view(x, [0.0, short - 0.01, 0.0])[0] == 1 and view(x, [0.0, short + 0.01, 0.0])[0] == 0
    assert view(x, [0.0, -short + 0.01, 0.0])[0] == 1 and view(x, [0.0, -short - 0.01, 0.0])[0] == 0


def test_no_view_at_or_below_the_target():
    assert view(state(0.0, 0.0, 0.0, 0.3), [0.0, 0.0, 0.0])[0] == 0  # h = 0: the target is not seen
    assert view(state(1.0, 0.0, 0.0, 0.3), [0.0, 0.0, 1.5])[0] == 0
    assert view(state(1e-6, 0.0, 0.0, 0.0), [0.0, 0.0, 0.0])[0] == 1  # just above, right below the camera
