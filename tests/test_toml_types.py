"""TOML values of the wrong type: a one-line error naming the key (with its index or sub-key), the value and
the type (config/toml_io.py)."""

import pytest

from gmt_mpc import config
from gmt_mpc.errors import ConfigError

CASES = [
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


@pytest.mark.parametrize(("text", "message"), CASES, ids=[m.split(" ")[0] for _, m in CASES])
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
