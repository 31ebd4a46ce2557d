"""Shared test settings."""

import os
from pathlib import Path

from hypothesis import Phase, settings

#: Overrides that start 1 m up (gamma(0) < 0), so that the altitude QP is needed from the first steps. The
#: stored reference run (tests/reference.py) is defined with them.
LOW_START = ("initial.xi=[1.0,0.0,0.5,0.0,0.5,0.0]", "initial.allow_below_eq19=true")

settings.register_profile("default", deadline=None, max_examples=60, derandomize=True)
#: for the mutation run (tools/mutation.py), which runs the tests once per mutant: fewer examples, and no
#: shrinking (a failure is all a mutant needs; shrinking it would take most of the run)
settings.register_profile("mutation", deadline=None, max_examples=20, derandomize=True,
                          phases=[Phase.explicit, Phase.reuse, Phase.generate])
settings.load_profile(os.environ.get("GMT_MPC_HYPOTHESIS_PROFILE", "default"))

# The compiled engine's graph runs uncompiled in the tests (the same graph in CasADi's virtual machine):
# compiling one takes about a minute per scenario variant. tests/test_engines.py compiles one on purpose.
os.environ.setdefault("GMT_MPC_CC", "none")

#: tools/mutation.py: the test files of the module under mutation (comma-separated names); the others are
#: not collected
_MUTATION_TESTS = os.environ.get("GMT_MPC_MUTATION_TESTS")


def pytest_ignore_collect(collection_path: Path, config: object) -> bool | None:
    """Under tools/mutation.py, skip the test files that are not the module's."""
    if _MUTATION_TESTS is None or not collection_path.name.startswith("test_") or collection_path.suffix != ".py":
        return None
    return collection_path.name not in _MUTATION_TESTS.split(",")
