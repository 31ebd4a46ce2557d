"""Shared test settings."""

from hypothesis import settings

#: Overrides that start 1 m up (gamma(0) < 0), so that the altitude QP is needed from the first steps. The
#: stored reference run (tests/reference.py) is defined with them.
LOW_START = ("initial.xi=[1.0,0.0,0.5,0.0,0.5,0.0]", "initial.allow_below_eq19=true")

settings.register_profile("default", deadline=None, max_examples=60, derandomize=True)
settings.load_profile("default")
