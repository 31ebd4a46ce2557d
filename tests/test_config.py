"""Scenario loading, validation rules, overrides and the TOML round trip."""

import dataclasses
import subprocess
import sys
import warnings

import pytest

from gmt_mpc import build, config
from gmt_mpc.errors import ConfigError, LemmaWarning

BUNDLED = ("paper-nominal", "paper-accel-error", "terrain", "paper-literal")


def test_bundled_scenarios_are_listed_with_a_description():
    names = config.bundled()
    assert set(BUNDLED) <= set(names)
    assert all(names[n] for n in BUNDLED)


@pytest.mark.parametrize("name", BUNDLED)
def test_dump_and_load_round_trip(name, tmp_path):
    sc = config.load(name)
    assert sc.name == name
    path = tmp_path / "s.toml"
    path.write_text(config.dumps(sc))
    again = config.load(path)
    assert again == sc
    assert config.dumps(again) == config.dumps(sc)


def test_defaults_are_the_papers_where_it_gives_them():
    sc = config.Scenario()
    assert (sc.rates.control_hz, sc.rates.guidance_hz) == (100.0, 10.0)  # Table 2
    assert sc.guidance.epsilon_m == 2.0 and sc.guidance.dz0_m == 2.8  # Table 3
    assert sc.initial.xi == (2.0, 0.0, 0.5, 0.0, 0.5, 0.0)  # xi(0) in cm, read as m
    assert sc.disturbance.x == config.Channel(2.0, 70.0, "cos")  # §5
    assert sc.quadrotor.Ixx == 0.0069


@pytest.mark.parametrize(("overrides", "match"), [
    (["translational.N=30"], r"translational.N \(30\) must be <= translational.P \(10\)"),
    (["translational.N=0"], r"translational.N \(0\) must be >= 1"),
    (["translational.Q=[1,-1,1]"], r"translational.Q\[1\] \(-1.0\) must be >= 0"),
    (["rotational.R=0"], r"rotational.R \(0.0\) must be > 0"),
    (["guidance.epsilon_m=0"], r"guidance.epsilon_m \(0.0\) must be > 0 \(eq. 14\)"),
    (["sensors.uav_error_m=[0.1,-0.1,0.1]"], r"sensors.uav_error_m\[1\] \(-0.1\) must be >= 0"),
    (["rates.guidance_hz=30"], r"rates.guidance_hz \(30.0\): the guidance period must be a whole multiple"),
    (["rates.control_hz=0"], r"rates.control_hz \(0.0\) must be > 0"),
    (["duration_s=-1"], r"duration_s \(-1.0\) must be > 0"),
    (["camera.fov_deg=[45,60]"], r"camera.fov_deg .* breaks Assumption 2"),
    (["translational.qp_solver=gurobi"], r"translational.qp_solver: solver \('gurobi'\) is unknown; available: exact"),
    (["translational.discretization=tustin"], r"translational.discretization"),
    (["translational.P=0.25s"], r"translational.P .* whole number"),
    (["quadrotor.m=0"], r"quadrotor.m \(0.0\) must be > 0"),
    (["translational.N=two"], r"translational.N \('two'\) must be int or str|translational.N"),
    (["guidance.epsilon_m=\"big\""], r"guidance.epsilon_m \('big'\) must be a number"),
    (["initial.xi=[1,2]"], r"initial.xi has 2 values, must have 6"),
    (["vehicles=[\"proposed\",\"quad3\"]"], r"vehicles \('quad3'\) must be one of"),
])
def test_rules_name_the_key(overrides, match):
    with pytest.raises(ConfigError, match=match):
        build.load("paper-nominal", overrides)  # the schema's rules and the physics' (the solver check)


def test_assumption2_override():
    sc = config.load("paper-nominal", ["camera.fov_deg=[45,45]", "camera.allow_narrow=true"])
    assert sc.camera.fov_deg == (45.0, 45.0)


def test_unknown_key_suggests_the_nearest(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[translational]\nQQ = [1, 1, 1]\n')
    with pytest.raises(ConfigError, match=r"unknown key translational.QQ \(did you mean translational.Q\?\)"):
        config.load(path)
    path.write_text('[guidanse]\nepsilon_m = 2.0\n')
    with pytest.raises(ConfigError, match=r"unknown key guidanse \(did you mean guidance\?\)"):
        config.load(path)


def test_bad_sources(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown scenario 'paper-nominl' \(did you mean 'paper-nominal'\?\)"):
        config.load("paper-nominl")
    with pytest.raises(ConfigError, match="cannot read scenario file"):
        config.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        config.load(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError, match="not UTF-8"):
        config.load(binary)


@pytest.mark.parametrize(("assignment", "match"), [
    ("translational.NN=2", r"overrides: unknown key translational.NN \(did you mean translational.N\?\)"),
    ("nosuch.key=1", "overrides: unknown key nosuch.key"),
    ("translational=2", "translational .* must be a table"),
    ("translational.Q=[1,2", "cannot parse value"),
    ("no-equals-sign", "must look like KEY=VALUE"),
])
def test_bad_overrides(assignment, match):
    with pytest.raises(ConfigError, match=match):
        config.load("paper-nominal", [assignment])


def test_overrides_parse_toml_values_and_bare_words():
    sc = config.load("paper-nominal", ["translational.N=2", "translational.P=1s", "seed=7",
                                       "translational.Q=[1.5, 2, 3]", "terrain.kind=hills"])
    assert sc.translational.N == 2 and sc.translational.P == "1s" and sc.seed == 7
    assert sc.translational.Q == (1.5, 2.0, 3.0)
    assert sc.terrain.kind == "hills"
    assert config.load("paper-nominal", duration_s=5.0).duration_s == 5.0


def test_scenario_is_immutable():
    sc = config.load("paper-nominal")
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.seed = 3


def test_loading_a_scenario_imports_no_solver_and_no_model():
    code = ("import sys, gmt_mpc.config as c; c.load('paper-nominal'); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('casadi', 'qpsolvers', 'osqp', 'daqp') "
            "or m.startswith(('gmt_mpc.qp', 'gmt_mpc.mpc', 'gmt_mpc.guidance', 'gmt_mpc.build', 'gmt_mpc.sim'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_physics_rules_are_builds():
    """config.load checks the data; build.check adds eq. (19) at the start and the solver being installed."""
    low = config.load("paper-nominal", ["initial.xi=[1.0,0,0.5,0,0.5,0]"])
    with pytest.raises(ConfigError, match=r"initial.xi: z \(1.0\) breaks eq. \(19\)"):
        build.check(low)
    assert build.check(config.load("paper-nominal")) == config.load("paper-nominal")
    lemma1 = config.load("paper-nominal", ["guidance.z0_mode=lemma1", "guidance.lemma1_margin_m=0.25"])
    assert build.z0_above_target_m(lemma1) == pytest.approx(3.25)  # Lemma 1: L_C + margin


def test_z0_above_target_is_the_guidance_law():
    """build's z_0 is guidance.z0_offset / z0_lemma1 (one definition); it warns only when asked."""
    from gmt_mpc import guidance

    nominal = config.load("paper-nominal")
    L_C = build.critical_region_m(nominal)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        assert build.z0_above_target_m(nominal) == guidance.z0_offset(0.0, 2.8, L_C, warn=False) == 2.8
    with pytest.warns(LemmaWarning, match=r"guidance.dz0_m \(2.8\)"):
        build.z0_above_target_m(nominal, warn=True)
    lemma1 = config.load("paper-nominal", ["guidance.z0_mode=lemma1"])
    assert build.z0_above_target_m(lemma1, warn=True) == guidance.z0_lemma1(0.0, L_C, 0.0) == pytest.approx(3.0)
