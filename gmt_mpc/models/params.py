"""The quadrotor's physical parameters (§5), as data: :mod:`.quadrotor` builds the model from them."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .. import _validate as v
from ..errors import FieldError

_RECORD = "QuadrotorParams"


def _rule(field: str, ok: bool, rule: str) -> None:
    """Raise a :class:`~gmt_mpc.errors.FieldError` of ``QuadrotorParams.<field>`` unless ``ok``."""
    if not ok:
        raise FieldError(_RECORD, field, rule)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters, SI units.

    The inertias and arm length are the paper's (§5). The paper gives no mass, motor constant, yaw
    coefficient or PWM timing; the defaults are an OS4-class vehicle (docs/paper-notes.md):

    Attributes
    ----------
    Ixx, Iyy, Izz : float
        Moments of inertia, kg m^2 (0.0069, 0.0069, 0.0137).
    J_r : float
        Rotor inertia, kg m^2 (5.51e-5); not used by eq. (1).
    l : float
        Arm length, m (0.27).
    m : float
        Mass, kg (0.65, chosen).
    g : float
        Gravity, m/s^2.
    k1 : float
        Thrust per unit voltage, N (eq. 3): 3.18825 = m g / 2 for the default mass, so that the vehicle
        hovers at ``v_i = 0.5`` (set it with ``m``: the hover voltage is ``m g / (4 k1)``).
    c_yaw : float
        Yaw moment per newton of thrust, m (0.024 = d/b of the OS4 simulator).
    h0, h1, T_pwm : float
        Duty-cycle constants of eq. (4), s: 1 ms, 1 ms, 20 ms (a 1-2 ms pulse every 20 ms).
    attitude_limits : tuple of float
        Bounds on ``|phi|, |theta|, |psi|``, rad (pi/4, pi/4, pi).
    """

    Ixx: float = 0.0069
    Iyy: float = 0.0069
    Izz: float = 0.0137
    J_r: float = 5.51e-5
    l: float = 0.27
    m: float = 0.65
    g: float = 9.81
    k1: float = 0.65 * 9.81 / 2
    c_yaw: float = 0.024
    h0: float = 1e-3
    h1: float = 1e-3
    T_pwm: float = 20e-3
    attitude_limits: tuple[float, float, float] = (math.pi / 4, math.pi / 4, math.pi)

    def __post_init__(self) -> None:
        for name in ("Ixx", "Iyy", "Izz", "l", "m", "g", "k1", "c_yaw", "T_pwm", "J_r", "h0", "h1"):
            value = getattr(self, name)
            if name in ("J_r", "h0", "h1"):
                _rule(name, v.real(f"{_RECORD}.{name}", value) >= 0, f"({value!r}) must be >= 0")
            else:
                _rule(name, v.real(f"{_RECORD}.{name}", value) > 0, f"({value!r}) must be > 0")
        _rule("k1", 4.0 * self.k1 > self.m * self.g,
              f"({self.k1}) must exceed m g / 4 ({self.m * self.g / 4}) so that the motors can lift the vehicle")
        _rule("attitude_limits", len(self.attitude_limits) == 3, "must have 3 values (phi, theta, psi)")
        for name, lim in zip(("phi", "theta", "psi"), self.attitude_limits, strict=True):
            _rule(f"attitude_limits.{name}", v.real(f"{_RECORD}.attitude_limits.{name}", lim) > 0,
                  f"({lim!r}) must be > 0")

    # Coefficients of eq. (1), with the paper's names.
    @property
    def a(self) -> tuple[float, float, float]:
        """``a1 = (Iyy-Izz)/Ixx, a2 = (Izz-Ixx)/Iyy, a3 = (Ixx-Iyy)/Izz``."""
        return ((self.Iyy - self.Izz) / self.Ixx, (self.Izz - self.Ixx) / self.Iyy,
                (self.Ixx - self.Iyy) / self.Izz)

    @property
    def b(self) -> tuple[float, float, float]:
        """``b1 = l/Ixx, b2 = l/Iyy, b3 = c_yaw/Izz`` (b3 carries the yaw coefficient)."""
        return self.l / self.Ixx, self.l / self.Iyy, self.c_yaw / self.Izz

    @property
    def c(self) -> tuple[float, float, float]:
        """``c_i = b_i k1``, the gains of eq. (37) (undefined in the paper)."""
        k1 = self.k1
        return tuple(bi * k1 for bi in self.b)  # type: ignore[return-value]

    @property
    def hover_voltage(self) -> float:
        """``v_i`` that hovers: ``m g / (4 k1)``."""
        return self.m * self.g / (4.0 * self.k1)
