"""The altitude loop's input bounds are shifted by the reference's acceleration the right way (a reviewer's
finding, round seven: ``+ ddz_r`` for ``- ddz_r`` survived every test, since the shift is not logged on its
own). The QP bounds u_z, and the command is a_z = ddz_r + u_z, so with the shift right the applied a_z itself
stays within eq. (54)'s range [min(lo, hi), hi] whatever ddz_r is, and sits on its ends where a bound binds:
hi = sqrt(T_max^2 - a_x^2 - a_y^2) - g, lo = max(sqrt(T_min^2 - a_x^2 - a_y^2), |a_x| / tan(theta_max),
|a_y| / tan(phi_max)) - g. The sign flipped, a_z leaves the range by 2 |ddz_r| where a bound binds."""

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.build import translational_mpc
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS
from gmt_mpc.sim.vehicle import VehicleGuidance

#: the exact solver's feasibility tolerance (gmt_mpc.qp.exact), what a bound may be missed by
FEASIBILITY = 1e-9


@pytest.mark.parametrize("overrides", [
    ["duration_s=30"],  # the bundled scenario: the lower bound binds (the lift floor after bursts)
    ["duration_s=20", "translational.collective_range=[0.4, 0.6]"],  # a narrower range: both bind
])
def test_the_applied_altitude_command_stays_within_eq54(overrides):
    sc = config.load("constrained", overrides)
    k = VehicleGuidance(sc, True, translational_mpc(sc))
    g = simulate(sc, progress=False).vehicles["proposed"].guidance
    col = {c: g[:, GUIDANCE_COLUMNS.index(c)] for c in ("a_x", "a_y", "a_z", "u_max_z")}
    lateral = col["a_x"] ** 2 + col["a_y"] ** 2
    hi = np.sqrt(np.maximum(k.thrust_max**2 - lateral, 0.0)) - k.g
    lo = np.minimum(np.maximum.reduce([np.sqrt(np.maximum(k.thrust_min**2 - lateral, 0.0)),
                                       np.abs(col["a_x"]) / k.tan_theta, np.abs(col["a_y"]) / k.tan_phi]) - k.g, hi)
    a_z = col["a_z"]
    assert np.all(a_z <= hi + FEASIBILITY) and np.all(a_z >= lo - FEASIBILITY)
    at_lo = np.abs(a_z - lo) <= FEASIBILITY
    at_hi = np.abs(a_z - hi) <= FEASIBILITY
    ddz_r = hi - col["u_max_z"]  # u_max_z = hi - ddz_r: where the bounds bind, the reference accelerates
    assert at_lo.any() and np.abs(ddz_r[at_lo]).max() > 0.1
    if "translational.collective_range=[0.4, 0.6]" in overrides:
        assert at_hi.any() and np.abs(ddz_r[at_hi]).max() > 0.1
