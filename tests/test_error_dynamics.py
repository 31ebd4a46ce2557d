"""The error model (eq. 44-48) and its prediction matrices (eq. 50) against independent numpy."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

import gmt_mpc as g

A_C = np.array([[0.0, 1, 0], [0, 0, 0], [1, 0, 0]])
B_C = np.array([[0.0], [1], [0]])


def textbook_prediction(A, B, P, N):
    """F = [A; ...; A^P], G[i, j] = A^(i-j) B, written with plain loops."""
    n = A.shape[0]
    F = np.vstack([np.linalg.matrix_power(A, i) for i in range(1, P + 1)])
    G = np.zeros((n * P, N))
    for i in range(P):
        for j in range(min(i + 1, N)):
            G[i * n:(i + 1) * n, j] = (np.linalg.matrix_power(A, i - j) @ B).ravel()
    return F, G


def test_euler_matches_eq_46():
    T = 0.1
    m = g.ErrorModel(Ts=T, discretization="euler")
    np.testing.assert_array_equal(m.A, [[1, T, 0], [0, 1, 0], [T, 0, 1]])
    np.testing.assert_array_equal(m.B, [[0], [T], [0]])
    assert m.B[0, 0] == 0.0  # C B = 0: e(k+1) does not depend on the input


def test_continuous_model_from_casadi():
    m = g.ErrorModel(Ts=0.05)
    np.testing.assert_array_equal(m.A_c, A_C)
    np.testing.assert_array_equal(m.B_c, B_C)


@given(Ts=st.floats(1e-3, 2.0))
def test_exact_matches_scipy_expm(Ts):
    m = g.ErrorModel(Ts=Ts, discretization="exact")
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3:] = A_C, B_C
    ref = scipy.linalg.expm(aug * Ts)
    np.testing.assert_allclose(m.A, ref[:3, :3], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(m.B, ref[:3, 3:], rtol=1e-12, atol=1e-14)


def test_exact_hand_values():
    T = 0.1
    m = g.ErrorModel(Ts=T, discretization="exact")
    np.testing.assert_allclose(m.A, [[1, T, 0], [0, 1, 0], [T, T**2 / 2, 1]], atol=1e-15)
    np.testing.assert_allclose(m.B.ravel(), [T**2 / 2, T, T**3 / 6], atol=1e-15)


@given(Ts=st.floats(1e-3, 1.0), P=st.integers(1, 12), data=st.data(),
       disc=st.sampled_from(["euler", "exact"]))
def test_prediction_matches_textbook(Ts, P, data, disc):
    N = data.draw(st.integers(1, P))
    m = g.ErrorModel(Ts=Ts, discretization=disc)
    F, G = m.prediction(P, N)
    F_ref, G_ref = textbook_prediction(m.A, m.B, P, N)
    assert F.shape == (3 * P, 3) and G.shape == (3 * P, N)
    np.testing.assert_allclose(F, F_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(G, G_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"Ts": 0.0}, "Ts"), ({"Ts": -1.0}, "Ts"), ({"Ts": float("nan")}, "Ts"),
    ({"Ts": 0.1, "discretization": "tustin"}, "discretization"),
])
def test_bad_model_arguments(kwargs, match):
    with pytest.raises(g.ParameterError, match=match):
        g.ErrorModel(**kwargs)


def test_bad_type_is_type_error():
    with pytest.raises(g.ParameterTypeError, match="Ts"):
        g.ErrorModel(Ts="fast")
    with pytest.raises(TypeError):
        g.ErrorModel(Ts=None)


@pytest.mark.parametrize(("P", "N", "match"), [(3, 5, r"N \(5\) must be <= P \(3\)"), (3, 0, "N"),
                                                (0, 0, "N"), (2.5, 1, "P")])
def test_bad_horizons(P, N, match):
    with pytest.raises(g.GmtMpcError, match=match):
        g.ErrorModel(0.1).prediction(P, N)
