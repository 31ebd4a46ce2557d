"""Each value rule of the scenario schema at its boundary: the last value it accepts and the first it rejects;
and values of the wrong type.

A rule that is removed, loosened (N <= P + 1) or tightened (N < P) moves one of these; the message must name
the key and the value.
"""

import warnings

import pytest

from gmt_mpc import config
from gmt_mpc.errors import ConfigError

# (override key, accepted values, rejected values, what the message says)
BOUNDARIES = [
    ("translational.N", [10], [11], r"translational.N \(11\) must be <= translational.P \(10\)"),
    ("rotational.N", [20], [21], r"rotational.N \(21\) must be <= rotational.P \(20\)"),
    ("translational.N", ['"1.0s"'], ['"1.1s"'], r"translational.N \(1.1s\) must be <= translational.P \(10\)"),
    ("translational.R", [1e-9], [0.0, -1.0], r"translational.R \(.*\) must be > 0"),
    ("rotational.R", [1e-9], [0.0], r"rotational.R \(0.0\) must be > 0"),
    ("translational.alpha", [1e-9, 0.999999], [0.0, 1.0], r"translational.alpha \(.*\) must be in \(0, 1\)"),
    ("rotational.alpha", [0.5], [1.0], r"rotational.alpha \(1.0\) must be in \(0, 1\)"),
    ("translational.Q", ["[0, 0, 0]"], ["[0, -1e-9, 0]"], r"translational.Q\[1\] \(-1e-09\) must be >= 0"),
    ("translational.collective_range", ["[0.0, 1.0]", "[0.4, 0.41]"], ["[0.5, 0.5]", "[-0.01, 0.5]", "[0.2, 1.01]"],
     r"translational.collective_range \(.*\) must satisfy 0 <= min < max <= 1"),
    ("translational.tilt_fraction", [1.0, 1e-9], [0.0, 1.0001],
     r"translational.tilt_fraction \(.*\) must be in \(0, 1\]"),
    ("rates.plant_substeps", [1], [0], r"rates.plant_substeps \(0\) must be >= 1"),
    ("rates.guidance_hz", [100.0, 50.0], [200.0, 30.0], r"rates.guidance_hz \(.*\): the guidance period must be"),
    ("rates.control_hz", [], [0.0], r"rates.control_hz \(0.0\) must be > 0"),
    ("rates.guidance_hz", [], [0.0], r"^rates.guidance_hz \(0.0\) must be > 0$"),
    ("rotational.N", ['"0.2s"'], ['"0.21s"'], r"^rotational.N \(0.21s\) must be <= rotational.P \(20\)$"),
    ("guidance.epsilon_m", [1e-9], [0.0], r"guidance.epsilon_m \(0.0\) must be > 0 \(eq. 14\)"),
    ("guidance.dz0_m", [1e-9], [0.0], r"guidance.dz0_m \(0.0\) must be > 0"),
    ("guidance.lemma1_margin_m", [0.0], [-1e-9], r"guidance.lemma1_margin_m \(-1e-09\) must be >= 0"),
    ("guidance.bound_uav_m", ["[0, 0, 0]"], ["[0, 0, -0.1]"], r"guidance.bound_uav_m\[2\] \(-0.1\) must be >= 0"),
    ("guidance.bound_mt_m", ["[0, 0, 0]"], ["[-0.1, 0, 0]"], r"guidance.bound_mt_m\[0\] \(-0.1\) must be >= 0"),
    ("sensors.dropout_probability", [0.0, 0.999], [1.0, -0.01],
     r"sensors.dropout_probability \(.*\) must be in \[0, 1\)"),
    ("sensors.uav_error_m", ["[0, 0, 0]"], ["[0, -0.1, 0]"], r"sensors.uav_error_m\[1\] \(-0.1\) must be >= 0"),
    ("sensors.mt_error_m", ["[0, 0, 0]"], ["[0, 0, -0.1]"], r"sensors.mt_error_m\[2\] \(-0.1\) must be >= 0"),
    ("sensors.accel_error_period_s", [1e-9], [0.0], r"sensors.accel_error_period_s \(0.0\) must be > 0"),
    ("camera.fov_deg", ["[53.2, 179.9]"], ["[53.1, 60]", "[60, 180]", "[0, 60]"], r"camera.fov_deg \(.*\)"),
    ("duration_s", [0.1], [0.0, 0.09], r"duration_s \(0\.0?9?\) must be"),
    ("terrain.amplitude_m", [0.0], [-1e-9], r"terrain.amplitude_m \(-1e-09\) must be >= 0"),
    ("terrain.wavelength_m", [1e-9], [0.0], r"terrain.wavelength_m \(0.0\) must be > 0"),
    ("terrain.kind", ['"hills"'], ['"hill"'], r"terrain.kind \('hill'\) must be one of 'flat', 'hills'"),
    ("disturbance.theta.start_s", [0.0], [-1.0], r"disturbance.theta.start_s \(-1.0\) must be >= 0"),
    ("disturbance.psi.wave", ['"cos"'], ['"tan"'], r"disturbance.psi.wave \('tan'\) must be one of 'sin', 'cos'"),
    ("target.segments", ["[{start_s = 0.0}, {start_s = 0.0}]", "[{start_s = 1.0}, {start_s = 2.0}]"],
     ["[{start_s = 2.0}, {start_s = 1.0}]"],
     r"target.segments\[1\].start_s \(1.0\) is before target.segments\[0\].start_s \(2.0\): start_s must be in "
     r"increasing order"),
    ("target.segments", [], ["[{start_s = -1.0}]"], r"target.segments\[0\].start_s \(-1.0\) must be >= 0"),
    ("seed", [0], [-1], r"seed \(-1\) must be >= 0"),
]


def load(*overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return config.load("paper-nominal", list(overrides))


@pytest.mark.parametrize(("key", "good", "bad", "message"), BOUNDARIES, ids=[b[0] for b in BOUNDARIES])
def test_rule_boundary(key, good, bad, message):
    extra = ["translational.P=10"] if key.startswith("translational.") else []
    for value in good:
        load(*extra, f"{key}={value}")
    for value in bad:
        with pytest.raises(ConfigError, match=message):
            load(*extra, f"{key}={value}")


def test_narrow_camera_is_accepted_only_when_asked():
    with pytest.raises(ConfigError, match=r"breaks Assumption 2.*camera.allow_narrow = true"):
        load("camera.fov_deg=[45, 45]")
    assert load("camera.fov_deg=[45, 45]", "camera.allow_narrow=true").camera.fov_deg == (45.0, 45.0)
    with pytest.raises(ConfigError, match=r"must be in \(0, 180\)"):
        load("camera.fov_deg=[0, 45]", "camera.allow_narrow=true")


def test_a_choice_with_nothing_near_has_no_hint():
    with pytest.raises(ConfigError, match=r"^sensors.mode \('qqqqqqq'\) must be one of 'uniform', 'bias', 'none'$"):
        load('sensors.mode="qqqqqqq"')


@pytest.mark.parametrize("value", ["1.5", '"1"', "true", "[1]"])
def test_an_integer_key_takes_only_an_integer(value):
    with pytest.raises(ConfigError, match=r"^seed"):
        load(f"seed={value}")
    with pytest.raises(ConfigError, match=r"^rates\.plant_substeps"):
        load(f"rates.plant_substeps={value}")


def test_very_narrow_camera_is_allowed_when_asked():
    assert load("camera.fov_deg=[0.5, 0.5]", "camera.allow_narrow=true").camera.fov_deg == (0.5, 0.5)


def test_override_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match=r"^overrides: unknown key zzzzzz$"):  # nothing near: no hint
        load("zzzzzz=1")
    with pytest.raises(ConfigError, match=r"^overrides: seed is not a table$"):  # a number has no fields
        load("seed.x=1")
    with pytest.raises(ConfigError, match=r"^overrides: unknown key guidance.epsilon_m.x$"):  # a float has none
        load("guidance.epsilon_m.x=1")
    path = tmp_path / "s.toml"
    path.write_text("guidance = 1\n")
    with pytest.raises(ConfigError, match=r"^overrides: guidance is not a table$"):
        config.load(path, ["guidance.epsilon_m=2.0"])
    with pytest.raises(ConfigError, match=r"^overrides guidance.epsilon_m: empty value$"):
        load("guidance.epsilon_m=")


def test_an_override_value_may_hold_an_equals_sign():
    sc = load("target.segments=[{start_s = 1.5, accel_mps2 = [0.5, 0.0]}]")
    assert sc.target.segments[0].start_s == 1.5 and sc.target.segments[0].accel_mps2 == (0.5, 0.0)


def test_vehicle_list_rules():
    assert load('vehicles=["fixed-altitude"]').vehicles == ("fixed-altitude",)
    kinds = "'proposed', 'fixed-altitude', 'nmpc-fov'"
    with pytest.raises(ConfigError, match=rf"^vehicles must name at least one of {kinds}$"):
        load("vehicles=[]")
    with pytest.raises(ConfigError, match="has a repeat"):
        load('vehicles=["proposed", "proposed"]')
    with pytest.raises(ConfigError, match=rf"vehicles \('other'\) must be one of {kinds}"):
        load('vehicles=["other"]')


@pytest.mark.parametrize(("key", "value"), [("sensors.mode", "uniformm"), ("sensors.accel_error_mode", "sin"),
                                            ("guidance.z0_mode", "lemma"), ("translational.discretization", "eulr"),
                                            ("translational.fallback_rule", "papr")])
def test_choices_suggest_the_nearest(key, value):
    with pytest.raises(ConfigError, match=rf"{key} \('{value}'\) must be one of .*\(did you mean '\w"):
        load(f'{key}="{value}"')

# TOML values of the wrong type: the error names the key (with its index or sub-key), the value and the type
TYPE_CASES = [
    ('[translational]\nP = 1.5\n', "translational.P (1.5) must be int or str"),
    ('[translational]\nqp_settings = {eps = [1]}\n',
     "translational.qp_settings.eps ([1]) must be float or int or str or bool"),
    ('[translational]\nqp_settings = 5\n', "translational.qp_settings (5) must be a table"),
    ('[translational]\nQ = 5\n', "translational.Q (5) must be an array"),
    ('[translational]\nQ = [1, 2]\n', "translational.Q has 2 values, must have 3"),
    ('[translational]\nQ = [1, "a", 3]\n', "translational.Q[1] ('a') must be a number"),
    ('vehicles = ["proposed", 3]\n', "vehicles[1] (3) must be str"),
    ('vehicles = "proposed"\n', "vehicles ('proposed') must be an array"),
    ('guidance = 1\n', "guidance (1) must be a table"),
    ('[camera]\nallow_narrow = 1\n', "camera.allow_narrow (1) must be true or false"),
    ('[target]\nsegments = [{start_s = "x"}]\n', "target.segments[0].start_s ('x') must be a number"),
]


@pytest.mark.parametrize(("text", "message"), TYPE_CASES, ids=[m.split(" ")[0] for _, m in TYPE_CASES])
def test_wrong_types_are_named(tmp_path, text, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        config.load(path)
    assert str(err.value) == message


def test_values_of_the_right_types_load(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('vehicles = ["fixed-altitude"]\n[translational]\nP = "1s"\nN = 2\n'
                    'qp_settings = {eps_abs = 1e-9, verbose = false, x = "y"}\n'
                    '[target]\nsegments = [{start_s = 1, accel_mps2 = [0.5, 0]}]\n')
    sc = config.load(path)
    assert sc.vehicles == ("fixed-altitude",) and (sc.translational.P, sc.translational.N) == ("1s", 2)
    assert sc.translational.qp_settings == {"eps_abs": 1e-9, "verbose": False, "x": "y"}
    assert sc.target.segments[0].start_s == 1.0 and isinstance(sc.target.segments[0].start_s, float)
    assert sc.target.segments[0].accel_mps2 == (0.5, 0.0)


def test_source_errors_name_the_source(tmp_path):
    names = ", ".join(config.bundled())
    with pytest.raises(ConfigError) as err:
        config.load("qqqqqq")
    assert str(err.value) == f"unknown scenario 'qqqqqq'; bundled: {names}"  # nothing near: no hint
    with pytest.raises(ConfigError) as err:
        config.load("paper-nominl")
    assert str(err.value) == f"unknown scenario 'paper-nominl' (did you mean 'paper-nominal'?); bundled: {names}"
    missing = tmp_path / "missing.toml"
    with pytest.raises(ConfigError) as err:
        config.load(str(missing))  # a name ending in .toml is a file, even as a string
    assert str(err.value) == f"cannot read scenario file {str(missing)!r}: No such file or directory"
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError) as err:
        config.load(binary)
    assert str(err.value) == f"cannot read scenario file {str(binary)!r}: not UTF-8 text"
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError) as err:
        config.load(bad)
    assert str(err.value).startswith(f"invalid TOML in {bad}: ")


def test_unknown_keys_in_a_file_are_named_with_their_table(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[guidance]\nepsilonn = 1.0\n")
    with pytest.raises(ConfigError) as err:
        config.load(path)
    assert str(err.value) == "unknown key guidance.epsilonn (did you mean guidance.epsilon_m?)"
    path.write_text("qqqqqq = 1\n")
    with pytest.raises(ConfigError) as err:
        config.load(path)
    assert str(err.value) == "unknown key qqqqqq"


def test_a_file_in_utf8_with_non_ascii_text(tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes('description = "γ ≥ 0, λ < 0"\n'.encode())
    assert config.load(path).description == "γ ≥ 0, λ < 0"


def test_a_pair_takes_two_values_and_a_nested_table_must_be_one(tmp_path):
    with pytest.raises(ConfigError, match=r"^translational.collective_range has 3 values, must have 2$"):
        load("translational.collective_range=[0.1, 0.2, 0.3]")
    path = tmp_path / "s.toml"
    path.write_text("[disturbance]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"^overrides: disturbance.x is not a table$"):
        config.load(path, ["disturbance.x.amplitude=2.0"])
