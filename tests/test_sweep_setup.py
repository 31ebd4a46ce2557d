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
