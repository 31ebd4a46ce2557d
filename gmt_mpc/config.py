"""Scenario configuration: typed dataclasses, loaded from TOML and validated in one place.

Every parameter is one field with a default, a unit (in its name or docstring) and a rule. The loader
rejects unknown keys (with the nearest known one), wrong types and broken rules with a
:class:`~gmt_mpc.errors.ConfigError` whose message names the key, e.g.
``translational.N (5) must be <= translational.P (3)``. :func:`dump` writes the fully resolved scenario
back as TOML, which :func:`load` accepts unchanged.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from .errors import ConfigError, GmtMpcError
from .guidance import ErrorBounds, LemmaWarning, critical_region, z_reference
from .models.quadrotor import QuadrotorParams
from .models.target import Terrain
from .mpc import RULES, horizon_steps
from .qp.registry import check

DISCRETIZATIONS = ("euler", "exact")
SENSOR_MODES = ("uniform", "bias", "none")
ACCEL_ERROR_MODES = ("none", "bias", "uniform", "sine")
Z0_MODES = ("offset", "lemma1")
TERRAINS = ("flat", "hills")
WAVES = ("sin", "cos")
VEHICLES = ("proposed", "fixed-altitude")


def _rule(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def _positive(where: str, value: float) -> None:
    _rule(value > 0, f"{where} ({value}) must be > 0")


def _nonnegative(where: str, values: tuple[float, ...] | float) -> None:
    for val in values if isinstance(values, tuple) else (values,):
        _rule(val >= 0, f"{where} ({values}) must be >= 0")


def _one_of(where: str, value: str, options: tuple[str, ...]) -> None:
    if value not in options:
        near = difflib.get_close_matches(value, options, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ConfigError(f"{where} ({value!r}) must be one of {', '.join(map(repr, options))}{hint}")


@dataclass(frozen=True)
class Rates:
    """Loop rates. The guidance period must be a whole number of control periods."""

    control_hz: float = 100.0  #: attitude loop (T_eta = 0.01 s, Table 2)
    guidance_hz: float = 10.0  #: guidance / translational loop (T_xi = 0.1 s)
    plant_substeps: int = 1  #: RK4 steps of the plant per control period

    def validate(self, w: str) -> None:
        _positive(f"{w}.control_hz", self.control_hz)
        _positive(f"{w}.guidance_hz", self.guidance_hz)
        _rule(self.plant_substeps >= 1, f"{w}.plant_substeps ({self.plant_substeps}) must be >= 1")
        ratio = self.control_hz / self.guidance_hz
        _rule(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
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
        _one_of(f"{w}.discretization", self.discretization, DISCRETIZATIONS)
        try:
            P, N = horizon_steps(f"{w}.P", self.P, Ts), horizon_steps(f"{w}.N", self.N, Ts)
        except GmtMpcError as exc:
            raise ConfigError(str(exc)) from None
        _rule(N <= P, f"{w}.N ({self.N}) must be <= {w}.P ({self.P})")
        _nonnegative(f"{w}.Q", self.Q)
        _rule(self.R > 0, f"{w}.R ({self.R}) must be > 0 (eq. 49)")
        _rule(0 < self.alpha < 1, f"{w}.alpha ({self.alpha}) must be in (0, 1)")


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
        _one_of(f"{w}.fallback_rule", self.fallback_rule, RULES)
        lo, hi = self.collective_range
        _rule(0.0 <= lo < hi <= 1.0, f"{w}.collective_range ({list(self.collective_range)}) must satisfy "
              "0 <= min < max <= 1 (fractions of the full collective thrust 4 k1)")
        _rule(0.0 < self.tilt_fraction <= 1.0, f"{w}.tilt_fraction ({self.tilt_fraction}) must be in (0, 1]")
        try:
            check(self.qp_solver)
        except GmtMpcError as exc:
            raise ConfigError(f"{w}.qp_solver: {exc}") from None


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
    """§3: the critical region and z_0. Bounds in metres, ``(x, y, z)``."""

    epsilon_m: float = 2.0
    z0_mode: str = "offset"  #: "offset": z_0 = z_mt_hat + dz0_m (Table 3); "lemma1": z_0 = L_C + z_mt_hat + margin
    dz0_m: float = 2.8
    lemma1_margin_m: float = 0.0
    bound_uav_m: tuple[float, float, float] = (0.10, 0.15, 0.10)
    bound_mt_m: tuple[float, float, float] = (0.10, 0.15, 0.10)

    @property
    def critical_region_m(self) -> float:
        """L_C of eq. (14)-(15) for these bounds."""
        return critical_region(self.epsilon_m, ErrorBounds(self.bound_uav_m, self.bound_mt_m))

    @property
    def z0_above_target_m(self) -> float:
        """z_0 - z_mt_hat: ``dz0_m`` (offset) or ``L_C + lemma1_margin_m`` (Lemma 1)."""
        return self.critical_region_m + self.lemma1_margin_m if self.z0_mode == "lemma1" else self.dz0_m

    def validate(self, w: str) -> None:
        _rule(self.epsilon_m > 0, f"{w}.epsilon_m ({self.epsilon_m}) must be > 0 (eq. 14)")
        _one_of(f"{w}.z0_mode", self.z0_mode, Z0_MODES)
        _positive(f"{w}.dz0_m", self.dz0_m)
        _nonnegative(f"{w}.lemma1_margin_m", self.lemma1_margin_m)
        _nonnegative(f"{w}.bound_uav_m", self.bound_uav_m)
        _nonnegative(f"{w}.bound_mt_m", self.bound_mt_m)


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
        _rule(0.0 <= self.dropout_probability < 1.0,
              f"{w}.dropout_probability ({self.dropout_probability}) must be in [0, 1)")
        _one_of(f"{w}.mode", self.mode, SENSOR_MODES)
        _nonnegative(f"{w}.uav_error_m", self.uav_error_m)
        _nonnegative(f"{w}.mt_error_m", self.mt_error_m)
        _one_of(f"{w}.accel_error_mode", self.accel_error_mode, ACCEL_ERROR_MODES)
        _positive(f"{w}.accel_error_period_s", self.accel_error_period_s)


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
            _rule(0 < val < 180, f"{w}.fov_deg ({self.fov_deg}) must be in (0, 180)")
            _rule(self.allow_narrow or 2 * math.tan(math.radians(val) / 2) >= 1.0,
                  f"{w}.fov_deg ({self.fov_deg}) breaks Assumption 2 (full angle >= 53.13 deg so that the "
                  f"footprint is at least the height); set {w}.allow_narrow = true to accept it")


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

    def validate(self, w: str) -> None:
        starts = [s.start_s for s in self.segments]
        _rule(starts == sorted(starts), f"{w}.segments start_s ({starts}) must be in increasing order")
        _nonnegative(f"{w}.segments.start_s", tuple(starts))


@dataclass(frozen=True)
class TerrainConfig:
    """Ground under the target: "flat" at ``height_m``, or "hills" (see ``Terrain.hills``)."""

    kind: str = "flat"
    height_m: float = 0.0
    amplitude_m: float = 1.5
    wavelength_m: float = 40.0

    def validate(self, w: str) -> None:
        _one_of(f"{w}.kind", self.kind, TERRAINS)
        _nonnegative(f"{w}.amplitude_m", self.amplitude_m)
        _positive(f"{w}.wavelength_m", self.wavelength_m)

    def build(self) -> Terrain:
        """The :class:`~gmt_mpc.models.target.Terrain` this section describes."""
        if self.kind == "hills":
            hills = Terrain.hills(self.amplitude_m, self.wavelength_m)
            if self.height_m == 0.0:
                return hills
            base = self.height_m
            return Terrain(lambda x, y: base + hills.height(x, y), name="hills")
        return Terrain.flat(self.height_m)


@dataclass(frozen=True)
class Channel:
    """One disturbance ``amplitude * u(t - start_s) * wave(omega t)`` (§5)."""

    amplitude: float = 0.0
    start_s: float = 0.0
    wave: str = "sin"
    omega_rad_s: float = 1.0

    def validate(self, w: str) -> None:
        _one_of(f"{w}.wave", self.wave, WAVES)
        _nonnegative(f"{w}.start_s", self.start_s)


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

    def validate(self, w: str) -> None:
        for name in ("z", "x", "y", "phi", "theta", "psi"):
            getattr(self, name).validate(f"{w}.{name}")


@dataclass(frozen=True)
class Initial:
    """Initial state: ``xi = [z, dz, x, dx, y, dy]`` (m, m/s), ``eta = [phi, dphi, theta, dtheta, psi, dpsi]``."""

    xi: tuple[float, float, float, float, float, float] = (2.0, 0.0, 0.5, 0.0, 0.5, 0.0)
    eta: tuple[float, float, float, float, float, float] = (0.0,) * 6
    #: accept a start that breaks eq. (19) at k = 0 (gamma(0) <= 0), e.g. to exercise the QP fallback
    allow_below_eq19: bool = False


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

    def validate(self) -> Scenario:
        """Check every rule; returns ``self`` so that calls chain."""
        _positive("duration_s", self.duration_s)
        _rule(self.seed >= 0, f"seed ({self.seed}) must be >= 0")
        _rule(len(self.vehicles) >= 1, "vehicles must name at least one of 'proposed', 'fixed-altitude'")
        for veh in self.vehicles:
            _one_of("vehicles", veh, VEHICLES)
        _rule(len(set(self.vehicles)) == len(self.vehicles), f"vehicles ({self.vehicles}) has a repeat")
        self.rates.validate("rates")
        self.translational.validate("translational", 1.0 / self.rates.guidance_hz)
        self.rotational.validate("rotational", 1.0 / self.rates.control_hz)
        for name in ("guidance", "sensors", "camera", "target", "terrain", "disturbance"):
            getattr(self, name).validate(name)
        self._check_start()
        return self

    def _check_start(self) -> None:
        """Eq. (19) at k = 0 with exact measurements, and Lemma 1's bound on z_0 (a warning)."""
        g = self.guidance
        L_C = g.critical_region_m
        if g.z0_mode == "offset" and g.dz0_m < L_C:
            warnings.warn(f"guidance.dz0_m ({g.dz0_m}) is below L_C ({L_C:.3g} m): z_0 breaks Lemma 1 "
                          "(z_0 >= L_C + z_mt); the sufficient condition of Lemma 3 is then not guaranteed",
                          LemmaWarning, stacklevel=3)
        z, _, x, _, y, _ = self.initial.xi
        xm, ym = self.target.position_m
        z_mt = self.terrain.build()(xm, ym)
        gamma0 = z - z_reference(x - xm, y - ym, z_mt + g.z0_above_target_m) + g.epsilon_m
        _rule(gamma0 > 0 or self.initial.allow_below_eq19,
              f"initial.xi: z ({z}) breaks eq. (19) at k = 0: gamma(0) = e_z(0) + epsilon = {gamma0:.3g} m <= 0 "
              "with exact measurements; start higher or set initial.allow_below_eq19 = true")


# -- TOML <-> dataclasses -------------------------------------------------------------------------------

def _fields(cls: type) -> dict[str, tuple[Any, Any]]:
    """``name -> (type, default)`` of the init fields of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    return {f.name: (hints[f.name], f.default) for f in dataclasses.fields(cls) if f.init}


def _convert(value: Any, tp: Any, where: str) -> Any:
    """``value`` from TOML as type ``tp`` (floats accept integers), or a ConfigError naming ``where``."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} ({value!r}) must be a table")
        return _build(tp, value, where)
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if type(None) in args and value is None:
            return None
        for arg in args:
            if arg is not type(None) and _matches(value, arg):
                return _convert(value, arg, where)
        names = " or ".join(getattr(a, "__name__", str(a)) for a in args if a is not type(None))
        raise ConfigError(f"{where} ({value!r}) must be {names}")
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where} ({value!r}) must be a table")
        _, val_tp = typing.get_args(tp)
        return {str(k): _convert(v, val_tp, f"{where}.{k}") for k, v in value.items()}
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} ({value!r}) must be an array")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where} has {len(value)} values, must have {len(args)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if not _matches(value, tp):
        raise ConfigError(f"{where} ({value!r}) must be {'a number' if tp is float else tp.__name__}")
    if tp is float:
        out = float(value)
        if not math.isfinite(out):
            raise ConfigError(f"{where} ({value!r}) must be finite")
        return out
    return value


def _matches(value: Any, tp: Any) -> bool:
    if tp is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(tp, type):
        return isinstance(value, tp)
    return True


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    """Dataclass ``cls`` from a TOML table, defaults for missing keys."""
    known = _fields(cls)
    prefix = f"{where}." if where else ""
    for key in data:
        if key not in known:
            near = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
            raise ConfigError(f"unknown key {prefix}{key}{hint}")
    kwargs = {k: _convert(v, known[k][0], f"{prefix}{k}") for k, v in data.items()}
    if cls is QuadrotorParams:
        try:
            return cls(**kwargs)
        except GmtMpcError as exc:
            raise ConfigError(str(exc).replace("QuadrotorParams.", f"{prefix}")) from None
    return cls(**kwargs)


def from_dict(data: dict[str, Any]) -> Scenario:
    """A validated :class:`Scenario` from a TOML-like dict."""
    return _build(Scenario, data, "").validate()


def to_dict(obj: Any) -> Any:
    """The TOML-ready dict of a dataclass (tuples as lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def dumps(scenario: Scenario) -> str:
    """The fully resolved scenario as TOML."""
    return tomli_w.dumps(to_dict(scenario))


# -- files, bundled scenarios and overrides ---------------------------------------------------------------


def bundled() -> dict[str, str]:
    """Names and one-line descriptions of the scenarios shipped with the package."""
    out = {}
    for entry in sorted(resources.files("gmt_mpc.scenarios").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[:-5]] = str(data.get("description", "")).strip().splitlines()[0:1]
    return {k: (v[0] if v else "") for k, v in out.items()}


def read(source: str | Path) -> dict[str, Any]:
    """The raw TOML dict of a bundled scenario name or a file path."""
    path = Path(source)
    if isinstance(source, str) and not source.endswith(".toml") and not path.exists():
        names = bundled()
        if source not in names:
            near = difflib.get_close_matches(source, names, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"unknown scenario {source!r}{hint}; bundled: {', '.join(names)}")
        text = resources.files("gmt_mpc.scenarios").joinpath(f"{source}.toml").read_text(encoding="utf-8")
        where = f"scenario {source!r}"
    else:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read scenario file {str(path)!r}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"cannot read scenario file {str(path)!r}: not UTF-8 text") from None
        where = str(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML in {where}: {exc}") from None


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply ``KEY=VALUE`` (dotted key, TOML value; bare words are strings) to a raw scenario dict."""
    key, sep, text = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {assignment!r} must look like KEY=VALUE, e.g. translational.N=2")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        if not text.strip() or any(c in text for c in "[]{}\"'=,"):
            raise ConfigError(f"--set {key}: cannot parse value {text.strip()!r} as TOML") from None
        value = text.strip()
    _set(data, key, value, "--set: ")


def _set(data: dict[str, Any], key: str, value: Any, context: str = "") -> None:
    """Put ``value`` at dotted ``key`` of a raw scenario dict, if the key names a scenario field."""
    parts = key.split(".")
    node: Any = data
    cls: Any = Scenario
    for i, part in enumerate(parts):
        known = _fields(cls) if dataclasses.is_dataclass(cls) else {}
        if part not in known:
            near = difflib.get_close_matches(part, known, n=1)
            hint = f" (did you mean {'.'.join([*parts[:i], near[0]])}?)" if near else ""
            raise ConfigError(f"{context}unknown key {key}{hint}")
        cls = known[part][0]
        if i == len(parts) - 1:
            node[part] = value
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{context}{'.'.join(parts[: i + 1])} is not a table")


def load(source: str | Path = "paper-nominal", overrides: tuple[str, ...] | list[str] = (),
         **changes: Any) -> Scenario:
    """Load and validate a scenario.

    Parameters
    ----------
    source : str or path
        A bundled scenario name (``gmt_mpc.config.bundled()``) or a TOML file.
    overrides : sequence of str
        ``"section.key=value"`` assignments, as ``gmt-mpc run --set``.
    **changes
        Top-level fields to replace (``seed=3``, ``duration_s=20.0``).
    """
    data = read(source)
    for assignment in overrides:
        apply_override(data, assignment)
    for key, value in changes.items():
        _set(data, key, value)
    return from_dict(data)

