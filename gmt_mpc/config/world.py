"""The schema of the world outside the vehicles: the target's manoeuvre, the terrain and the disturbances."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError
from .rules import nonnegative, one_of, positive

TERRAINS = ("flat", "hills")
WAVES = ("sin", "cos")


@dataclass(frozen=True)
class Segment:
    """From ``start_s`` on, the target accelerates at ``accel_mps2 = (a_x, a_y)`` (eq. 8)."""

    start_s: float = 0.0
    accel_mps2: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Target:
    """The ground target's manoeuvre: piecewise-constant planar accelerations."""

    position_m: tuple[float, float] = (0.0, 0.0)
    velocity_mps: tuple[float, float] = (0.0, 0.0)
    segments: tuple[Segment, ...] = ()
    #: Multiplies every segment's acceleration (a sweep's axis of manoeuvre strength; 1 = as given).
    accel_scale: float = 1.0

    def validate(self, w: str) -> None:
        nonnegative(f"{w}.accel_scale", self.accel_scale)
        starts = [s.start_s for s in self.segments]
        for i in range(1, len(starts)):
            if starts[i] < starts[i - 1]:
                raise ConfigError(f"{w}.segments[{i}].start_s ({starts[i]}) is before {w}.segments[{i - 1}]"
                                  f".start_s ({starts[i - 1]}): start_s must be in increasing order")
        if starts:
            nonnegative(f"{w}.segments[0].start_s", starts[0])


@dataclass(frozen=True)
class TerrainConfig:
    """Ground under the target: "flat" at ``height_m``, or "hills" (see ``Terrain.hills``).

    :func:`gmt_mpc.build.terrain` builds the :class:`~gmt_mpc.models.target.Terrain`.
    """

    kind: str = "flat"
    height_m: float = 0.0
    amplitude_m: float = 1.5
    wavelength_m: float = 40.0

    def validate(self, w: str) -> None:
        one_of(f"{w}.kind", self.kind, TERRAINS)
        nonnegative(f"{w}.amplitude_m", self.amplitude_m)
        positive(f"{w}.wavelength_m", self.wavelength_m)


@dataclass(frozen=True)
class Channel:
    """One disturbance ``amplitude * u(t - start_s) * wave(omega t)`` (§5)."""

    amplitude: float = 0.0
    start_s: float = 0.0
    wave: str = "sin"
    omega_rad_s: float = 1.0

    def validate(self, w: str) -> None:
        one_of(f"{w}.wave", self.wave, WAVES)
        nonnegative(f"{w}.start_s", self.start_s)


@dataclass(frozen=True)
class Disturbance:
    """§5's schedule. Translational channels in m/s^2 (the paper's N/kg); rotational in rad/s^2.

    The paper gives the rotational amplitudes in N m; 1 N m on Ixx = 0.0069 kg m^2 is 145 rad/s^2, more
    than the motors can produce (l k1 / Ixx = 125 rad/s^2), so they are read as angular accelerations.
    """

    z: Channel = Channel(1.0, 40.0, "sin")
    x: Channel = Channel(2.0, 70.0, "cos")
    y: Channel = Channel(2.0, 100.0, "cos")
    phi: Channel = Channel(1.0, 130.0, "sin")
    theta: Channel = Channel(1.0, 170.0, "cos")
    psi: Channel = Channel(1.0, 200.0, "cos")
    #: Multiplies the amplitudes of the translational channels z, x, y (a sweep's axis of wind strength).
    translational_scale: float = 1.0

    def validate(self, w: str) -> None:
        nonnegative(f"{w}.translational_scale", self.translational_scale)
        for name in ("z", "x", "y", "phi", "theta", "psi"):
            getattr(self, name).validate(f"{w}.{name}")
