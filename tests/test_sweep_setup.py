"""A sweep worker loads a grid point's scenario once and gives each run its seed: the same scenario as a
fresh load with the seed, and an edited scenario file is loaded again."""

import os

from gmt_mpc.build import load
from gmt_mpc.sweeps import Run, plan, point_scenario


def test_a_point_loaded_once_is_the_fresh_load_with_each_seed():
    runs = plan("paper-accel-error", {"target.accel_scale": [0.5, 1.2]}, [0, 3, 7], ["duration_s=4"])
    for run in runs:
        assert point_scenario("paper-accel-error", ["duration_s=4"], run) == \
            load("paper-accel-error", run.overrides(["duration_s=4"]))


def test_an_edited_scenario_file_is_loaded_again(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "s"\nduration_s = 3.0\n')
    run = Run(0, (), 1)
    assert point_scenario(str(path), [], run).duration_s == 3.0
    path.write_text('name = "s"\nduration_s = 5.0\n')
    os.utime(path, ns=(1, 1))  # a different stamp even within the file system's time resolution
    assert point_scenario(str(path), [], run).duration_s == 5.0


# -- build.check(reuse=True): a sweep worker's runs check the scenario's rules once ----------------------
import dataclasses  # noqa: E402

import pytest  # noqa: E402

from gmt_mpc import build, memory  # noqa: E402
from gmt_mpc.errors import ConfigError  # noqa: E402


@pytest.fixture
def counted(monkeypatch):
    """``build._check`` counted, with an empty record of passed scenarios."""
    monkeypatch.setattr(build, "_PASSED", set())
    calls = []
    real = build._check
    monkeypatch.setattr(build, "_check", lambda sc, logs: (calls.append(sc.seed), real(sc, logs)))
    return calls


def test_reuse_checks_the_rules_once_per_scenario_whatever_the_seed(counted):
    sc = load("paper-nominal")
    counted.clear()  # load's own check
    for seed in (0, 1, 7, 1):
        assert build.check(dataclasses.replace(sc, seed=seed), reuse=True).seed == seed
    assert counted == [0]
    build.check(dataclasses.replace(sc, seed=5))  # without reuse: every rule, every time
    build.check(dataclasses.replace(sc, duration_s=3.0, seed=2), reuse=True)  # another scenario
    assert counted == [0, 5, 2]


def test_reuse_never_passes_a_bad_seed_or_a_changed_rule(counted):
    sc = load("paper-nominal")
    build.check(sc, reuse=True)
    with pytest.raises(ConfigError, match=r"^seed \(-1\) must be >= 0$"):
        build.check(dataclasses.replace(sc, seed=-1), reuse=True)
    with pytest.raises(ConfigError, match=r"^seed \(1\.5\) must be int$"):
        build.check(dataclasses.replace(sc, seed=1.5), reuse=True)
    with pytest.raises(ConfigError, match=r"^duration_s \(-2\.0\) must be > 0"):
        build.check(dataclasses.replace(sc, duration_s=-2.0, seed=3), reuse=True)
    bad_start = dataclasses.replace(sc.initial, xi=(-5.0, 0.0, 0.5, 0.0, 0.5, 0.0))
    with pytest.raises(ConfigError, match=r"^initial\.xi: z \(-5\.0\) breaks eq\. \(19\)"):
        build.check(dataclasses.replace(sc, initial=bad_start, seed=3), reuse=True)


def test_reuse_never_passes_a_scenario_that_failed(counted):
    bad = dataclasses.replace(load("paper-nominal"), duration_s=-1.0)
    for seed in (0, 1):
        with pytest.raises(ConfigError, match=r"^duration_s \(-1\.0\) must be > 0"):
            build.check(dataclasses.replace(bad, seed=seed), reuse=True)


@pytest.mark.parametrize(("section", "change", "message"), [
    ("translational", {"N": 99}, r"^translational\.N \(99\) must be <= translational\.P"),
    ("rotational", {"R": -1.0}, r"^rotational\.R \(-1\.0\) must be > 0"),
    ("rates", {"plant_substeps": 0}, r"^rates\.plant_substeps \(0\) must be >= 1"),
    ("nmpc", {"solver": "nosuch"}, r"nmpc\.solver"),
    (None, {"vehicles": ("nosuch",)}, r"^vehicles"),
    (None, {"name": "a b"}, r"^name \('a b'\)"),
    (None, {"seed": True}, r"^seed \(True\) must be int$"),
])
def test_reuse_checks_every_section_again_after_a_change(counted, section, change, message):
    """After a pass, a breaking change anywhere (each section, the vehicles, the name, a bool seed) is caught."""
    sc = load("paper-nominal")
    build.check(dataclasses.replace(sc, seed=1), reuse=True)
    changed = (dataclasses.replace(sc, **{section: dataclasses.replace(getattr(sc, section), **change)})
               if section else dataclasses.replace(sc, **change))
    with pytest.raises(ConfigError, match=message):
        build.check(changed, reuse=True)


def test_reuse_is_only_for_the_scenario_class_itself(counted):
    @dataclasses.dataclass(frozen=True)
    class Mine(type(load("paper-nominal"))):
        pass

    sc = Mine(**{f.name: getattr(load("paper-nominal"), f.name) for f in dataclasses.fields(Mine)})
    counted.clear()
    for seed in (0, 1):
        build.check(dataclasses.replace(sc, seed=seed), reuse=True)
    assert counted == [0, 1]


def test_reuse_checks_the_free_memory_every_time(counted, monkeypatch):
    sc = load("paper-nominal")
    counted.clear()  # load's own check
    build.check(sc, reuse=True)
    monkeypatch.setattr(memory, "available", lambda: 1000)
    with pytest.raises(ConfigError, match=r"more than the .* this machine has"):
        build.check(dataclasses.replace(sc, seed=4), reuse=True)
    assert counted == [0]
