"""Ground moving target, eq. (8), on a terrain ``z_mt = h(x, y)``.

The target moves in the plane as a double integrator driven by ``(a_x^mt, a_y^mt)``; its altitude follows
the terrain, so ``dz_mt = grad h . v`` and ``a_z^mt = v' Hess(h) v + grad h . a`` (by CasADi's AD).
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from .. import _validate as v

#: A terrain: a function of CasADi symbols ``(x, y)`` that returns the height (m); use ``casadi`` math.
TerrainFunction = Callable[[ca.SX, ca.SX], ca.SX]


class Terrain:
    """A smooth terrain ``h(x, y)`` with its derivatives, from a CasADi-compatible function.

    Parameters
    ----------
    height : callable
        ``height(x, y)`` built from CasADi operations (``casadi.sin`` etc.), in metres.
    name : str
        A label for reports.
    """

    def __init__(self, height: TerrainFunction, name: str = "custom") -> None:
        self.name = name
        x, y = ca.SX.sym("x"), ca.SX.sym("y")
        try:
            h = ca.SX(height(x, y))
        except Exception as exc:  # a user function that is not CasADi-compatible
            raise v.ParameterTypeError(f"terrain {name!r}: height(x, y) must accept CasADi symbols ({exc})"
                                       ) from exc
        if h.shape != (1, 1):
            raise v.ParameterError(f"terrain {name!r}: height(x, y) must return a scalar, got {h.shape}")
        p = ca.vertcat(x, y)
        grad, hess = ca.hessian(h, p)[::-1]
        self.height = ca.Function("terrain", [x, y], [h], ["x", "y"], ["h"])
        self.gradient = ca.Function("terrain_grad", [x, y], [grad], ["x", "y"], ["grad"])
        self.hessian = ca.Function("terrain_hess", [x, y], [hess], ["x", "y"], ["hess"])
        probe = [float(self.height(px, py)) for px, py in ((0.0, 0.0), (1.3, -2.1))]
        if not np.all(np.isfinite(probe)):
            # math.sin(x) and float(x) turn a CasADi symbol into NaN without an error
            raise v.ParameterError(f"terrain {name!r}: height(x, y) is not finite at (0, 0) or (1.3, -2.1); "
                                   "build it from casadi operations, not math.*")

    def __call__(self, x: float, y: float) -> float:
        return float(self.height(x, y))

    @classmethod
    def flat(cls, z: float = 0.0) -> Terrain:
        """Flat ground at height ``z`` m."""
        z = v.real("z", z)
        return cls(lambda x, y: z + 0 * x, name="flat")

    @classmethod
    def hills(cls, amplitude: float = 1.5, wavelength: float = 40.0) -> Terrain:
        """Rolling hills ``A sin(2 pi x / L) cos(2 pi y / (1.3 L))``: amplitude ``A`` m, wavelength ``L`` m."""
        amp = v.nonnegative("amplitude", amplitude)
        k = 2 * np.pi / v.positive("wavelength", wavelength)
        return cls(lambda x, y: amp * ca.sin(k * x) * ca.cos(k * y / 1.3), name="hills")


class TargetModel:
    """The target of eq. (8) on a terrain.

    Planar state ``s = [x, dx, y, dy]``, input ``a = [a_x, a_y]``. :attr:`full_state` returns the paper's
    ``xi_mt = [z, dz, x, dx, y, dy]`` and ``a_z^mt``. The planar double integrator itself is advanced
    exactly, for the whole run at once, by :func:`gmt_mpc.sim.exogenous.generate`.

    Parameters
    ----------
    terrain : Terrain, optional
        The ground ``z_mt = h(x, y)``; flat at 0 m by default.
    """

    def __init__(self, terrain: Terrain | None = None) -> None:
        self.terrain = terrain or Terrain.flat()
        s = ca.SX.sym("s", 4)
        a = ca.SX.sym("a", 2)
        pos, vel = ca.vertcat(s[0], s[2]), ca.vertcat(s[1], s[3])
        h = self.terrain.height(pos[0], pos[1])
        grad = self.terrain.gradient(pos[0], pos[1])
        hess = self.terrain.hessian(pos[0], pos[1])
        dz = ca.dot(grad, vel)
        az = ca.mtimes([vel.T, hess, vel]) + ca.dot(grad, a)
        self.full_state = ca.Function("target_full", [s, a],
                                      [ca.vertcat(h, dz, s[0], s[1], s[2], s[3]), az],
                                      ["s", "a"], ["xi_mt", "az"])
