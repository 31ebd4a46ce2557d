"""Shared test settings."""

import json
import os
from pathlib import Path

import pytest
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


def _statistics_run() -> bool:
    """Whether this is mutmut's statistics run (which records the functions each test calls)."""
    return os.environ.get("MUTANT_UNDER_TEST") == "stats"


def mutation_scope(fixture_name: str, config: pytest.Config) -> str:
    """A module-scoped fixture's scope: "function" in mutmut's statistics run, so that every test using it
    is recorded as calling what the fixture calls (not only the module's first test, which would then be
    the only one run against those functions' mutants)."""
    return "function" if _statistics_run() else "module"


@pytest.fixture(autouse=True)
def _fresh_caches_in_mutation_statistics() -> None:
    """In mutmut's statistics run, each test starts without the process's cached graphs (the compiled
    engines, the target's map), so that each test that uses one is recorded as calling the functions that
    build it (the guidance law, the attitude period): else only the first test of a graph would be run
    against their mutants."""
    if _statistics_run():
        from gmt_mpc.sim import compiled, exogenous

        compiled._ENGINES.clear()
        exogenous._target_map.cache_clear()


def mutation_preload() -> None:
    """Load, once per process, what the exact solver's first solve loads and no mutant can change: Numba's
    compiled region kernels (:func:`gmt_mpc.qp.exact.region_kernel`, cached and not mutated: mutmut leaves
    decorated functions alone; about 0.4 s of CPU) and the modules of the robust path and the soft phase.
    Under tools/mutation.py (``GMT_MPC_MUTATION_PRELOAD``) it runs when mutmut's fork server collects the
    tests, so that each mutant's child process, forked from it, starts with them loaded instead of paying
    for them again. Nothing mutated is called: HiGHS's first instance (``kernels._first_highs``, mutated)
    is left to the child."""
    import importlib

    from gmt_mpc.qp.exact import region_kernel

    region_kernel()
    for module in ("scipy.linalg", "scipy.optimize", "highspy"):
        importlib.import_module(module)


def pytest_collection_finish(session: pytest.Session) -> None:
    """Under tools/mutation.py, preload what every mutant's run would load again (:func:`mutation_preload`)."""
    if os.environ.get("GMT_MPC_MUTATION_PRELOAD"):
        mutation_preload()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under tools/mutation.py, in a mutant's run: its tests fastest first, and those slower than a limit skipped.

    ``GMT_MPC_MUTATION_DURATIONS`` names mutmut's statistics (``mutmut-stats.json``, each test's duration in the
    clean run). mutmut's fork server hands a mutant's tests over in no particular order and stops at the first
    failure (``-x``), so running the fast ones first gives the same verdict sooner. ``GMT_MPC_MUTATION_SKIP_SLOWER``
    (seconds) skips the slower tests: a cheaper selection whose kills are a lower bound of the full one's
    (docs/testing.md, the sampling plan). The clean and statistics runs of mutmut are left as they are.
    """
    path = os.environ.get("GMT_MPC_MUTATION_DURATIONS")
    if not path or "__mutmut_" not in os.environ.get("MUTANT_UNDER_TEST", ""):
        return
    try:
        durations = json.loads(Path(path).read_text(encoding="utf-8"))["duration_by_test"]
    except (OSError, ValueError, KeyError):  # mutmut rewriting it: mutmut's order, every test (a full run)
        return
    items.sort(key=lambda item: durations.get(item.nodeid, 0.0))
    limit = os.environ.get("GMT_MPC_MUTATION_SKIP_SLOWER")
    if limit:
        skip = pytest.mark.skip(reason=f"slower than {limit} s in the clean run (GMT_MPC_MUTATION_SKIP_SLOWER)")
        for item in items:
            if durations.get(item.nodeid, 0.0) > float(limit):
                item.add_marker(skip)
