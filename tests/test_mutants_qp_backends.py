"""The adapters of the external QP backends: what their mutation run (tools/mutation.py qp-backends, round
five's sample) found untested."""

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.qp.registry import available, known, make_backend


def test_known_names_are_family_colon_solver_and_include_every_available_one():
    names = known()
    assert "exact" in names and set(available()) <= set(names)
    for name in names:
        family, _, solver = name.partition(":")
        assert family and (solver or name == family) and name.count(":") <= 1


@pytest.mark.parametrize("name", [n for n in available() if n.startswith("qpsolvers:")])
def test_a_qpsolvers_backend_is_named_by_its_solver(name):
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    backend = make_backend(name, mpc.qp(mpc.bounds(lower=-2.0)[0]))
    assert backend.name == name
    assert backend.solve(np.array([0.1, 0.0, 0.0, -2.0])).solver == name
