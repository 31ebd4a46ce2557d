"""Scenario configuration as data: the schema, TOML reading and writing, and where scenarios come from.

``from gmt_mpc import config; config.load("paper-nominal", ["translational.N=2"])`` reads a bundled
scenario (or a TOML file), applies overrides and checks the rules of the data. Nothing here imports a
solver or builds a model; :mod:`gmt_mpc.build` turns a :class:`Scenario` into the objects it needs and
checks the rules that need the physics.

Modules: :mod:`.schema` and :mod:`.world` (the dataclasses and their rules), :mod:`.toml_io` (the TOML
<-> dataclass converter), :mod:`.overrides` (``KEY=VALUE`` and grid specs), :mod:`.sources` (bundled
scenarios, files, :func:`load`).
"""

from ..choices import DISCRETIZATIONS
from ..errors import ConfigError
from .overrides import apply_override, assignment, parse_grid, parse_value
from .schema import (
    ACCEL_ERROR_MODES,
    SENSOR_MODES,
    VEHICLES,
    Z0_MODES,
    Camera,
    Guidance,
    Initial,
    Loop,
    Rates,
    Rotational,
    Scenario,
    Sensors,
    Translational,
)
from .sources import bundled, load, read
from .toml_io import dumps, from_dict, to_dict
from .world import TERRAINS, WAVES, Channel, Disturbance, Segment, Target, TerrainConfig

__all__ = ["ACCEL_ERROR_MODES", "DISCRETIZATIONS", "SENSOR_MODES", "TERRAINS", "VEHICLES", "WAVES", "Z0_MODES",
           "Camera", "Channel", "ConfigError", "Disturbance", "Guidance", "Initial", "Loop", "Rates", "Rotational",
           "Scenario", "Segment", "Sensors", "Target", "TerrainConfig", "Translational", "apply_override",
           "assignment", "bundled", "dumps", "from_dict", "load", "parse_grid", "parse_value", "read", "to_dict"]
