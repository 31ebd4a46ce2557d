"""Shared test settings."""

import os

from hypothesis import settings

#: Overrides that start 1 m up (gamma(0) < 0), so that the altitude QP is needed from the first steps. The
#: stored reference run (tests/reference.py) is defined with them.
LOW_START = ("initial.xi=[1.0,0.0,0.5,0.0,0.5,0.0]", "initial.allow_below_eq19=true")

settings.register_profile("default", deadline=None, max_examples=60, derandomize=True)
#: fewer examples for the mutation run (tools/mutation.py), which runs the tests once per mutant
settings.register_profile("mutation", deadline=None, max_examples=20, derandomize=True)
settings.load_profile(os.environ.get("GMT_MPC_HYPOTHESIS_PROFILE", "default"))
