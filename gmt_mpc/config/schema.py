"""The scenario schema: typed frozen dataclasses, one per section, and the rules each obeys.

Every parameter is one field with a default, a unit (in its name or docstring) and a rule. ``validate``
raises a :class:`~gmt_mpc.errors.ConfigError` whose message names the key, e.g.
``translational.N (5) must be <= translational.P (3)``. This is data only: the rules that need the
physics (eq. 19, Lemma 1, the installed solvers) live in :mod:`gmt_mpc.build`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from .._validate import horizon_steps
from ..choices import DISCRETIZATIONS, RULES, SAFE_INPUTS
from ..errors import ConfigError, ParameterError
from ..models.params import QuadrotorParams
from .rules import nonnegative, one_of, positive, rule
from .world import Disturbance, Target, TerrainConfig

SENSOR_MODES = ("uniform", "bias", "none")
ACCEL_ERROR_MODES = ("none", "bias", "uniform", "sine")
Z0_MODES = ("offset", "lemma1")
VEHICLES = ("proposed", "fixed-altitude")
#: Every vehicle kind ``vehicles`` may name; the default runs the paper's two (VEHICLES).
VEHICLE_KINDS = (*VEHICLES, "nmpc-fov")
#: A scenario name: it names the default run folder, so it is one plain path component.
NAME = re.compile(r"\w[\w.+-]{0,99}")


@dataclass(frozen=True)
class Rates:
    """Loop rates. The guidance period must be a whole number of control periods."""

    control_hz: float = 100.0  #: attitude loop (T_eta = 0.01 s, Table 2)
    guidance_hz: float = 10.0  #: guidance / translational loop (T_xi = 0.1 s)
    plant_substeps: int = 1  #: RK4 steps of the plant per control period

    def validate(self, w: str) -> None:
        positive(f"{w}.control_hz", self.control_hz)
        positive(f"{w}.guidance_hz", self.guidance_hz)
        rule(self.plant_substeps >= 1, f"{w}.plant_substeps ({self.plant_substeps}) must be >= 1")
        ratio = self.control_hz / self.guidance_hz
        rule(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
              f"{w}.guidance_hz ({self.guidance_hz}): the guidance period must be a whole multiple of the "
              f"control period 1/{w}.control_hz ({self.control_hz})")

    @property
    def steps_per_guidance(self) -> int:
        return round(self.control_hz / self.guidance_hz)


@dataclass(frozen=True)
class Loop:
    """MPC tuning of one loop (a Table 2 column). Horizons in steps, or seconds as ``"0.3s"``."""

    P: int | str = 10
    N: int | str = 3
    Q: tuple[float, float, float] = (30.0, 10.0, 30.0)  #: weights on [e, de/dt, int e]
    R: float = 1.0
    alpha: float = 0.7  #: discrete pole of the reference filter, in (0, 1)
    discretization: str = "exact"

    def validate(self, w: str, Ts: float) -> None:
        one_of(f"{w}.discretization", self.discretization, DISCRETIZATIONS)
        try:
            P, N = horizon_steps(f"{w}.P", self.P, Ts), horizon_steps(f"{w}.N", self.N, Ts)
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
        rule(N <= P, f"{w}.N ({self.N}) must be <= {w}.P ({self.P})")
        nonnegative(f"{w}.Q", self.Q)
        rule(self.R > 0, f"{w}.R ({self.R}) must be > 0 (eq. 49)")
        rule(0 < self.alpha < 1, f"{w}.alpha ({self.alpha}) must be in (0, 1)")


@dataclass(frozen=True)
class Translational(Loop):
    """The guidance loop's MPC, and how the altitude constraint (eq. 50) is solved."""

    qp_solver: str = "exact"  #: a backend name: "exact", "osqp", "qpsolvers:<name>", "casadi:<plugin>"
    qp_settings: dict[str, float | int | str | bool] = field(default_factory=dict)  #: the solver's own options
    fallback_rule: str = "horizon"  #: "horizon" or "paper" (§4.2); see docs/paper-notes.md
    #: enforce eq. (50)'s input bounds E_min <= E <= E_max (false: the paper's "passive" assumption)
    input_bounds: bool = True
    #: the collective thrust k1 sum(v_i) the altitude loop may command, as fractions of its maximum 4 k1;
    #: the rest is left to the attitude loop (docs/paper-notes.md, "Input bounds")
    collective_range: tuple[float, float] = (0.2, 0.8)
    #: the x-y loops may command up to this fraction of g tan(attitude limit)
    tilt_fraction: float = 1.0

    def validate(self, w: str, Ts: float) -> None:
        super().validate(w, Ts)
        one_of(f"{w}.fallback_rule", self.fallback_rule, RULES)
        lo, hi = self.collective_range
        rule(0.0 <= lo < hi <= 1.0, f"{w}.collective_range ({list(self.collective_range)}) must satisfy "
             "0 <= min < max <= 1 (fractions of the full collective thrust 4 k1)")
        rule(0.0 < self.tilt_fraction <= 1.0, f"{w}.tilt_fraction ({self.tilt_fraction}) must be in (0, 1]")


@dataclass(frozen=True)
class Rotational(Loop):
    """The attitude loop's MPC (eq. 55)."""

    P: int | str = 20
    N: int | str = 5
    Q: tuple[float, float, float] = (1e4, 10.0, 1e3)
    R: float = 0.1
    alpha: float = 0.8


@dataclass(frozen=True)
class Guidance:
    """§3: the critical region and z_0. Bounds in metres, ``(x, y, z)``.

    L_C and z_0 follow from these in :func:`gmt_mpc.build.critical_region_m` and
    :func:`gmt_mpc.build.z0_above_target_m`.
    """

    epsilon_m: float = 2.0
    z0_mode: str = "offset"  #: "offset": z_0 = z_mt_hat + dz0_m (Table 3); "lemma1": z_0 = L_C + z_mt_hat + margin
    dz0_m: float = 2.8
    lemma1_margin_m: float = 0.0
    bound_uav_m: tuple[float, float, float] = (0.10, 0.15, 0.10)
    bound_mt_m: tuple[float, float, float] = (0.10, 0.15, 0.10)

    def validate(self, w: str) -> None:
        rule(self.epsilon_m > 0, f"{w}.epsilon_m ({self.epsilon_m}) must be > 0 (eq. 14)")
        one_of(f"{w}.z0_mode", self.z0_mode, Z0_MODES)
        positive(f"{w}.dz0_m", self.dz0_m)
        nonnegative(f"{w}.lemma1_margin_m", self.lemma1_margin_m)
        nonnegative(f"{w}.bound_uav_m", self.bound_uav_m)
        nonnegative(f"{w}.bound_mt_m", self.bound_mt_m)


@dataclass(frozen=True)
class Sensors:
    """Measurement errors (eq. 10) and target-acceleration estimate errors (eq. 53).

    ``mode``: "uniform" draws each error uniformly within its bound at every guidance step, "bias" draws
    one constant per run, "none" measures exactly. ``accel_error_mode``: "bias" adds ``accel_error_mps2``
    as printed in §5, "uniform" draws uniformly within ``+-|accel_error_mps2|`` every step, "sine" uses
    ``accel_error_mps2 * sin(2 pi t / accel_error_period_s)``.
    """

    mode: str = "uniform"
    uav_error_m: tuple[float, float, float] = (0.10, 0.15, 0.10)
    mt_error_m: tuple[float, float, float] = (0.10, 0.15, 0.10)
    accel_error_mode: str = "none"
    accel_error_mps2: tuple[float, float, float] = (-0.5, -0.4, 0.1)  #: (x, y, z), §5
    accel_error_period_s: float = 20.0
    #: probability that a guidance step has no position fix (the guidance then holds the last one)
    dropout_probability: float = 0.0

    def validate(self, w: str) -> None:
        rule(0.0 <= self.dropout_probability < 1.0,
              f"{w}.dropout_probability ({self.dropout_probability}) must be in [0, 1)")
        one_of(f"{w}.mode", self.mode, SENSOR_MODES)
        nonnegative(f"{w}.uav_error_m", self.uav_error_m)
        nonnegative(f"{w}.mt_error_m", self.mt_error_m)
        one_of(f"{w}.accel_error_mode", self.accel_error_mode, ACCEL_ERROR_MODES)
        positive(f"{w}.accel_error_period_s", self.accel_error_period_s)


@dataclass(frozen=True)
class Camera:
    """A downward, gimbal-stabilised camera (Assumption 1) that yaws with the body.

    ``fov_deg`` are the full angles along the body x and y axes. Assumption 2 (footprint side >= height)
    needs both >= 2 atan(1/2) = 53.13 degrees.
    """

    fov_deg: tuple[float, float] = (60.0, 60.0)
    allow_narrow: bool = False  #: accept angles that break Assumption 2

    def validate(self, w: str) -> None:
        for val in self.fov_deg:
            rule(0 < val < 180, f"{w}.fov_deg ({self.fov_deg}) must be in (0, 180)")
            rule(self.allow_narrow or 2 * math.tan(math.radians(val) / 2) >= 1.0,
                  f"{w}.fov_deg ({self.fov_deg}) breaks Assumption 2 (full angle >= 53.13 deg so that the "
                  f"footprint is at least the height); set {w}.allow_narrow = true to accept it")


@dataclass(frozen=True)
class Initial:
    """Initial state: ``xi = [z, dz, x, dx, y, dy]`` (m, m/s), ``eta = [phi, dphi, theta, dtheta, psi, dpsi]``."""

    xi: tuple[float, float, float, float, float, float] = (2.0, 0.0, 0.5, 0.0, 0.5, 0.0)
    eta: tuple[float, float, float, float, float, float] = (0.0,) * 6
    #: accept a start that breaks eq. (19) at k = 0 (gamma(0) <= 0), e.g. to exercise the QP fallback
    allow_below_eq19: bool = False


#: The longest NMPC horizon, in guidance steps (docs/nmpc.md, "Horizon"): at 100 steps one real-time step
#: already takes about a 10 Hz guidance period (120 ms measured on a loaded core) and the OCP takes 3 s to
#: build; the build grows as P^2.5 (the condensed problem is dense), so 100,000 steps ran for minutes and
#: "1e9s" ran out of memory.
MAX_HORIZON_STEPS = 100


@dataclass(frozen=True)
class NMPC:
    """The ``nmpc-fov`` vehicle's nonlinear MPC (gmt_mpc/nmpc, docs/nmpc.md): eq. (6) with thrust and tilt
    as inputs, the true-footprint constraint (soft, exact L1 penalty), solved by name.

    Weights are on ``[e, de/dt, int e]`` as in eq. (49): ``Q`` for the footprint centre (x, y), ``Q_z`` for
    the altitude preference (``height_m`` above the measured target), ``R`` on the relative accelerations.
    """

    horizon: int | str = "2s"  #: steps, or seconds as "2s" (prediction = control horizon)
    #: "ipopt", "sqpmethod:<qp>" or "sqp-rti:<qp>" (the real-time iteration; <qp>: a CasADi conic
    #: plugin or a QP backend name that has one)
    solver: str = "sqp-rti:qpoases"
    settings: dict[str, float | int | str | bool] = field(default_factory=dict)  #: the solver's own options
    Q: tuple[float, float, float] = (30.0, 10.0, 30.0)
    Q_z: tuple[float, float, float] = (30.0, 10.0, 0.0)
    R: float = 1.0
    #: preferred height above the measured target, m, or "z0" for the guidance's z_0 offset (the height
    #: the paper's vehicles prefer): the constraint, not a law, makes the vehicle climb
    height_m: float | str = "z0"
    margin_m: float = 0.0  #: footprint margin beyond the one the error bounds (guidance.bound_*) give, m
    slack_penalty: float = 1e4  #: L1 weight on the footprint slacks (exact above the largest multiplier)
    max_iter: int = 30
    tolerance: float = 1e-6
    #: a solve longer than this fraction of the guidance period is late: the shifted previous plan is applied
    deadline_fraction: float = 1.0
    jit: bool = False  #: compile the NLP's functions to C (cached by content in ~/.cache/gmt-mpc)
    #: solvers tried in order when the solver fails (not when it is late), while the deadline has not passed
    fallback: tuple[str, ...] = ("sqp-rti:piqp",)
    #: the oldest shifted plan applied after a late or failed solve (steps, or seconds as "0.5s"); an older
    #: plan is replaced by the safe input
    plan_max_age: int | str = "0.5s"
    #: the input when the plan is too old: "linear-mpc" (eq. 51's first move, clipped to the input box) or "hover"
    safe_input: str = "linear-mpc"

    def validate(self, w: str, Ts: float, flies: bool = True) -> None:
        """The table's rules at guidance period ``Ts``; the horizon's bound only if an ``nmpc-fov`` vehicle
        ``flies`` (the default 2 s is 200 steps at 100 Hz, which a run of the paper's vehicles never builds)."""
        try:
            P = horizon_steps(f"{w}.horizon", self.horizon, Ts)
            age = horizon_steps(f"{w}.plan_max_age", self.plan_max_age, Ts)
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
        rule(not flies or P <= MAX_HORIZON_STEPS, f"{w}.horizon ({self.horizon!r}, {P} steps) must be at most "
             f"{MAX_HORIZON_STEPS} steps of 1/rates.guidance_hz: the OCP's build grows as P^2.5 (3 s and 140 MB "
             "at 100 steps, 18 s at 200), and at 100 one real-time step takes about a 10 Hz period (docs/nmpc.md)")
        rule(age < P, f"{w}.plan_max_age ({self.plan_max_age!r}, {age} steps) must be shorter than {w}.horizon "
             f"({self.horizon!r}, {P} steps): the plan has no input beyond it")
        one_of(f"{w}.safe_input", self.safe_input, SAFE_INPUTS)
        rule(len(set(self.fallback)) == len(self.fallback) and self.solver not in self.fallback,
             f"{w}.fallback ({list(self.fallback)}) must not repeat a name or {w}.solver ({self.solver!r})")
        nonnegative(f"{w}.Q", self.Q)
        nonnegative(f"{w}.Q_z", self.Q_z)
        rule(self.Q[0] > 0 and self.Q_z[0] > 0, f"{w}.Q[0] ({self.Q[0]}) and {w}.Q_z[0] ({self.Q_z[0]}) must be "
             "> 0 (the footprint centre and the altitude are tracked)")
        rule(self.R > 0, f"{w}.R ({self.R}) must be > 0 (eq. 49)")
        rule(self.height_m == "z0" or (not isinstance(self.height_m, str) and self.height_m > 0),
             f"{w}.height_m ({self.height_m!r}) must be > 0 (m) or \"z0\"")
        nonnegative(f"{w}.margin_m", self.margin_m)
        positive(f"{w}.slack_penalty", self.slack_penalty)
        rule(self.max_iter >= 1, f"{w}.max_iter ({self.max_iter}) must be >= 1")
        positive(f"{w}.tolerance", self.tolerance)
        positive(f"{w}.deadline_fraction", self.deadline_fraction)


@dataclass(frozen=True)
class Scenario:
    """A whole closed-loop scenario."""

    name: str = "custom"
    description: str = ""
    seed: int = 0
    duration_s: float = 250.0
    vehicles: tuple[str, ...] = VEHICLES
    rates: Rates = Rates()
    quadrotor: QuadrotorParams = QuadrotorParams()
    translational: Translational = Translational()
    rotational: Rotational = Rotational()
    guidance: Guidance = Guidance()
    sensors: Sensors = Sensors()
    camera: Camera = Camera()
    target: Target = Target()
    terrain: TerrainConfig = TerrainConfig()
    disturbance: Disturbance = Disturbance()
    initial: Initial = Initial()
    nmpc: NMPC = NMPC()

    def validate(self) -> Scenario:
        """Check every rule of the data; returns ``self`` so that calls chain.

        The rules that need the physics (eq. 19 at the start, Lemma 1, the solver being installed) are
        :func:`gmt_mpc.build.check`'s. A scenario built in Python has its types checked as a file's are.
        """
        from .toml_io import check_types  # toml_io builds Scenario objects: imported here, not at the top

        check_types(self)
        rule(NAME.fullmatch(self.name) is not None,
             f"name ({self.name!r}) must be a plain name of up to 100 letters, digits, '_', '.', '+', '-', "
             "starting with a letter or digit (it names the run folder)")
        positive("duration_s", self.duration_s)
        period = 1.0 / self.rates.guidance_hz if self.rates.guidance_hz > 0 else 0.0
        rule(self.duration_s >= period * (1 - 1e-9), f"duration_s ({self.duration_s}) must be at least one "
             f"guidance period, 1/rates.guidance_hz ({period:g} s)")
        rule(self.seed >= 0, f"seed ({self.seed}) must be >= 0")
        rule(len(self.vehicles) >= 1, f"vehicles must name at least one of {', '.join(map(repr, VEHICLE_KINDS))}")
        for veh in self.vehicles:
            one_of("vehicles", veh, VEHICLE_KINDS)
        rule(len(set(self.vehicles)) == len(self.vehicles), f"vehicles ({self.vehicles}) has a repeat")
        self.rates.validate("rates")
        self.translational.validate("translational", 1.0 / self.rates.guidance_hz)
        self.rotational.validate("rotational", 1.0 / self.rates.control_hz)
        self.nmpc.validate("nmpc", 1.0 / self.rates.guidance_hz, "nmpc-fov" in self.vehicles)
        for name in ("guidance", "sensors", "camera", "target", "terrain", "disturbance"):
            getattr(self, name).validate(name)
        return self
