"""The true camera footprint check (Assumption 1: downward, gimbal-stabilised, yawing with the body)."""

from __future__ import annotations

import math

import casadi as ca

from ..config import Camera
from ..models.quadrotor import PSI, X, Y, Z


def footprint(camera: Camera) -> ca.Function:
    """``(x[12], target_pos[3] = [x_mt, y_mt, z_mt]) -> [in_view, c_x, c_y]`` from true positions.

    ``c_x, c_y`` are the target's coordinates in the image, normalised so that the footprint's edges are
    at +-1 (body x and y axes, which yaw with psi). The footprint has half-sides ``h tan(fov/2)`` with
    ``h = z - z_mt``; ``in_view`` is 1 when ``h > 0`` and ``|c_x|, |c_y| <= 1``, else 0.
    """
    x = ca.SX.sym("x", 12)
    tp = ca.SX.sym("target", 3)
    tan_x, tan_y = (math.tan(math.radians(a) / 2) for a in camera.fov_deg)
    h = x[Z] - tp[2]
    dx, dy = tp[0] - x[X], tp[1] - x[Y]
    c, s = ca.cos(x[PSI]), ca.sin(x[PSI])
    safe_h = ca.fmax(h, 1e-9)
    cx = (c * dx + s * dy) / (safe_h * tan_x)
    cy = (-s * dx + c * dy) / (safe_h * tan_y)
    inside = ca.logic_and(h > 0, ca.logic_and(ca.fabs(cx) <= 1, ca.fabs(cy) <= 1))
    return ca.Function("footprint", [x, tp], [ca.vertcat(inside, cx, cy)], ["x", "target"], ["view"])
