"""Altitude guidance, §3: critical and trusted regions, z_0, z_r and the criteria gamma and lambda.

All lengths in metres. The camera footprint is the square ``L_FOV`` of eq. (11)-(12); the true footprint
check of the simulation uses the camera's actual angles.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import _scalar as sc
from . import _validate as v
from .errors import LemmaWarning, caller_level


@dataclass(frozen=True)
class ErrorBounds:
    """Upper bounds of the localisation errors, eq. (10), in metres (Table 3).

    Attributes
    ----------
    uav, mt : tuple of float
        ``(delta_x, delta_y, delta_z)`` bounds of the quadrotor and the target position errors.
    """

    uav: tuple[float, float, float] = (0.10, 0.15, 0.10)
    mt: tuple[float, float, float] = (0.10, 0.15, 0.10)

    def __post_init__(self) -> None:
        for who in ("uav", "mt"):
            vals = getattr(self, who)
            if len(vals) != 3:
                raise v.ParameterError(f"ErrorBounds.{who} has {len(vals)} values, must have 3 (x, y, z)")
            for axis, val in zip("xyz", vals, strict=True):
                v.nonnegative(f"ErrorBounds.{who}.{axis}", val)

    @property
    def delta_xy(self) -> float:
        """``Delta_x-y = max(|d_x^uav| + |d_x^mt|, |d_y^uav| + |d_y^mt|)`` (§3.1)."""
        return max(self.uav[0] + self.mt[0], self.uav[1] + self.mt[1])

    @property
    def delta_z(self) -> float:
        """``Delta_z``: the altitude errors' effect on the horizontal plane (§3.1).

        Taken as ``|d_z^mt| + |d_z^uav|`` (the paper's bar-Delta_z): with the footprint no smaller than
        the height (Assumption 2, a 90 degree full angle at the limit), an altitude error moves the footprint
        edge by at most half of itself on each side. Table 3 prints Delta_z = 20 cm = 10 + 10 cm.
        """
        return self.uav[2] + self.mt[2]


def critical_region(epsilon: float, bounds: ErrorBounds) -> float:
    """``L_C = epsilon + 2 (Delta_z + Delta_x-y)``, eq. (14)-(15).

    Parameters
    ----------
    epsilon : float
        The margin for target bursts faster than the quadrotor, metres, > 0.
    """
    eps = v.positive("epsilon", epsilon)
    return eps + 2.0 * (bounds.delta_z + bounds.delta_xy)


def trusted_region(z_hat: float, z_0: float) -> float:
    """``L_TR(z_hat) = z_hat - z_0`` above ``z_0``, else 0, eq. (16)."""
    return max(z_hat - z_0, 0.0)


def footprint_side(z_hat: float, z_0: float, L_C: float) -> float:
    """``L_FOV(z_hat) = L_TR(z_hat) + L_C``, eq. (12)."""
    return trusted_region(z_hat, z_0) + L_C


def z0_lemma1(z_mt_hat: float, L_C: float, margin: float = 0.0) -> float:
    """The lowest altitude Lemma 1 allows: ``z_0 = L_C + z_mt_hat (+ margin)``.

    Parameters
    ----------
    z_mt_hat : float
        Measured target altitude, m.
    L_C : float
        Side of the critical region, eq. (14)-(15), m.
    margin : float
        Extra height above Lemma 1's bound, m, >= 0.

    Returns
    -------
    float
        ``z_0``, m.
    """
    return L_C + z_mt_hat + v.nonnegative("margin", margin)


def z0_offset(z_mt_hat: float, dz0: float, L_C: float, warn: bool = True, name: str = "dz0") -> float:
    """``z_0 = z_mt_hat + dz0``, a fixed offset above the target (Table 3's Delta z0).

    This is the one place that checks Lemma 1 (``z_0 >= L_C + z_mt``) for an offset: it warns with
    :class:`~gmt_mpc.errors.LemmaWarning` when ``dz0 < L_C`` (Table 3: dz0 = 2.8 m but L_C = 3.0 m), and
    Lemma 3's sufficient condition, eq. (19), is then not guaranteed.

    Parameters
    ----------
    z_mt_hat : float
        Measured target altitude, m.
    dz0 : float
        Offset of ``z_0`` above the target, m.
    L_C : float
        Side of the critical region, eq. (14)-(15), m.
    warn : bool
        Warn when the offset breaks Lemma 1.
    name : str
        What the messages call ``dz0`` (a scenario passes its key, ``"guidance.dz0_m"``).

    Returns
    -------
    float
        ``z_0``, m.
    """
    dz0 = v.real(name, dz0)
    if warn and dz0 < L_C:
        warnings.warn(f"{name} ({dz0}) is below L_C ({L_C:.3g} m): z_0 breaks Lemma 1 (z_0 >= L_C + z_mt); "
                      "the sufficient condition of Lemma 3 is then not guaranteed. To silence it: say why in the "
                      "scenario's description (mention 'Lemma 1'), or set guidance.z0_mode = \"lemma1\", or "
                      "warnings.filterwarnings(\"ignore\", category=gmt_mpc.errors.LemmaWarning)", LemmaWarning,
                      stacklevel=caller_level())
    return z_mt_hat + dz0


def z_reference(e_x: float, e_y: float, z_0: float, adjust: bool = True) -> float:
    """Altitude reference: eq. (20) ``2 max(|e_x|, |e_y|) + z_0`` (proposed), or eq. (29) ``z_0``.

    Works on floats and on CasADi symbols (``adjust`` is a Python bool in both).
    """
    return 2.0 * sc.fmax(abs(e_x), abs(e_y)) + z_0 if adjust else z_0


def gamma(e_z: float, epsilon: float) -> float:
    """Lemma 3's criterion ``gamma = e_z + epsilon`` (> 0 keeps the target in view), eq. (19)."""
    return e_z + epsilon


def lam(e_z: float, e_x: float, e_y: float, epsilon: float) -> float:
    """Lemma 4's criterion ``lambda = e_z + epsilon - 2 min(|e_x|, |e_y|)`` (< 0: target lost), eq. (28).

    Works on floats and on CasADi symbols.
    """
    return e_z + epsilon - 2.0 * sc.fmin(abs(e_x), abs(e_y))


def loss_margin(bounds: ErrorBounds) -> float:
    """``2 Delta_z + 4 Delta_x-y``: how far below 0 ``lambda`` must be to prove the target lost.

    Lemma 4 (eq. 28) drops the error terms (``epsilon +- Delta_z ~ epsilon``). Without that approximation,
    eq. (30)-(31) with Lemma 2 give: for ``z_r = z_0`` and ``z_hat >= z_0``, ``lambda < -loss_margin``
    implies ``min(|x - x_mt|, |y - y_mt|) > L_FOV / 2``. ``lambda < 0`` alone does not.
    """
    return 2.0 * bounds.delta_z + 4.0 * bounds.delta_xy


class ReferenceFilter:
    """Smooths a reference and gives its first two derivatives without differencing.

    The paper filters references with a first-order filter of pole ``alpha`` (Table 2, after Camacho &
    Bordons: ``w(k) = alpha w(k-1) + (1 - alpha) r(k)``). The altitude loop also needs ``dz_r/dt`` and
    ``d2z_r/dt2`` (eq. 43, 44, 52); differencing the noisy ``z_r`` of eq. (20) would amplify the
    measurement noise. So the filter is ``order`` such first-order stages in series, each with the
    continuous pole ``-a``, ``a = -ln(alpha) / Ts`` (discrete pole ``alpha`` at period ``Ts``):

        x_0 = r,   dx_i/dt = a (x_{i-1} - x_i),   output x_n,
        dx_n/dt = a (x_{n-1} - x_n),   d2x_n/dt2 = a^2 (x_{n-2} - 2 x_{n-1} + x_n).

    With ``order = 2`` the second derivative contains ``r`` itself (noise passes with gain ``a^2``); with
    ``order = 3`` it does not. The input is held over each period, and the state is advanced exactly.

    Parameters
    ----------
    alpha : float
        Discrete pole in (0, 1); closer to 1 is smoother.
    Ts : float
        Update period, seconds.
    initial : float
        Initial reference (every stage starts at rest there).
    order : int
        Number of stages, >= 2.
    """

    def __init__(self, alpha: float, Ts: float, initial: float = 0.0, order: int = 3) -> None:
        self.alpha = v.real("alpha", alpha)
        if not 0.0 < self.alpha < 1.0:
            raise v.ParameterError(f"alpha ({alpha!r}) must be in (0, 1)")
        self.Ts = v.positive("Ts", Ts)
        self.order = v.integer("order", order, minimum=2)
        self.a = -math.log(self.alpha) / self.Ts
        n = self.order
        chain = np.zeros((n + 1, n + 1))  # [x_1..x_n, r]
        for i in range(n):
            chain[i, i] = -self.a
            chain[i, i - 1 if i else n] = self.a
        import scipy.linalg  # here, not at import: loading a scenario needs no scipy

        phi = scipy.linalg.expm(chain * self.Ts)
        self.Ad = phi[:n, :n]
        self.Bd = phi[:n, n]
        self._ad = tuple(tuple(float(a) for a in row) for row in self.Ad)
        self._bd = tuple(float(b) for b in self.Bd)
        self.x = np.full(n, v.real("initial", initial))

    def derivatives(self, x: Sequence, r: object) -> tuple:
        """``(z_r, dz_r/dt, d2z_r/dt2)`` for state ``x`` and input ``r``; works on floats and CasADi symbols."""
        a, n = self.a, self.order
        prev2 = r if n == 2 else x[n - 3]
        return x[n - 1], a * (x[n - 2] - x[n - 1]), a * a * (prev2 - 2 * x[n - 2] + x[n - 1])

    def advance(self, x: Sequence, r: object) -> list:
        """The state one period later, ``Ad x + Bd r`` (input ``r`` held); works on floats and CasADi symbols."""
        return [sum((a * xj for a, xj in zip(row, x, strict=True)), b * r)  # type: ignore[operator]
                for row, b in zip(self._ad, self._bd, strict=True)]

    def update(self, r: float) -> tuple[float, float, float]:
        """Output for input ``r`` (held for the coming period), then advance the state one period."""
        out = tuple(float(o) for o in self.derivatives(self.x, r))
        self.x = np.array(self.advance(self.x.tolist(), float(r)))
        return out  # type: ignore[return-value]
