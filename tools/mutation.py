"""Mutation testing of the core modules with mutmut 3 (not in CI: run it before a release).

Each core module gets its own mutmut work folder, ``.mutation/<module>/``, with its own ``[tool.mutmut]``
table: which files to mutate and which fast subset of the tests runs against them. mutmut then runs,
for each mutant, only the tests of that subset that call the mutated function. mutmut keeps its results
in the work folder, so a run that is stopped (Ctrl-C, end of a session) resumes where it stopped, and a
second run retries only the mutants of functions that changed since.

Usage (from the repository root, with ``pip install -e '.[test,mutation]'``)::

    nice -n 19 python tools/mutation.py                 # every core module, then the table
    nice -n 19 python tools/mutation.py guidance control
    nice -n 19 python tools/mutation.py --survivors config  # only the survivors again, after adding tests
    nice -n 19 python tools/mutation.py --fresh sim --only gmt_mpc/sim/loop.py  # some files only (kept)
    nice -n 19 python tools/mutation.py sim --mutants 'gmt_mpc.sim.vehicle.*'  # some mutants first
    nice -n 19 python tools/mutation.py qp --sample 150 --skip-slower 5  # a random 150 of the untried, cheaper
    nice -n 19 python tools/mutation.py --refresh-stats --survivors qp  # after a change: statistics, survivors
    python tools/mutation.py --report                   # the table and the survivors, no run
    python tools/mutation.py --report --diffs guidance  # with each survivor's diff
    python tools/mutation.py qp --verify tests/test_mutants_qp.py  # the open survivors against new tests, by hand

After each run the verdicts are kept in the repository, ``tools/mutation_state/<module>/`` (commit them): a new
checkout has no ``.mutation/``, and its first run restores them, so that only the functions changed since are
tried again (mutmut keeps a verdict while its function's hash is unchanged, and retries the functions that an
edited test file covered: add tests in new files to keep the verdicts of the others).

The score is ``killed / (mutants tried - equivalent)``: a timeout counts as killed (the mutant made the tests
hang), a mutant that no selected test reaches ("no tests") counts as survived, and the survivors read and
found equivalent (``tools/mutation_equivalent.toml``, each group with its reason) are left out.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import random
import shutil
import subprocess
import sys
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import tomli_w
from scipy.stats import binomtest

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / ".mutation"
#: The survivors read and found equivalent, grouped by reason (the score leaves them out).
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.toml"

#: The mutants tried with the cheaper selection of tests (``--skip-slower``), in the module's work folder.
SKIP_SLOWER = "skip_slower.json"
#: The random draws of untried mutants (``--sample``), in the module's work folder.
SAMPLES = "samples.json"
#: The verdicts kept in the repository, one folder per module (``save`` / ``restore``): mutmut's results live in
#: ``.mutation/``, which a new checkout does not have, and they cost hours of CPU.
STATE = ROOT / "tools" / "mutation_state"
#: What of mutmut's per-file records is kept: the verdicts, the hashes of the functions they are for (mutmut
#: keeps a verdict only while its function's hash is unchanged) and the durations its time-outs use. The source
#: spans are left out: mutmut writes them again when it makes the mutants.
KEPT = ("exit_code_by_key", "hash_by_function_name", "type_check_error_by_key", "durations_by_key",
        "estimated_durations_by_key")

#: Tests that are slow, start subprocesses (where mutmut's test-to-function map cannot see) or time
#: things; no module's subset runs them.
EXCLUDED = (
    "tests/test_hardening.py::test_ctrl_c_keeps_partial_results",
    "tests/test_backends.py::test_bench_qp_quick_json",
    "tests/test_backends.py::test_bench_closed_loop_same_outcome",
    "tests/test_backends.py::test_cli_rejects_bad_solver_lists",
    "tests/test_cli.py::test_console_script_show_then_run_round_trip",
    "tests/test_cli.py::test_module_entry_point",
    "tests/test_config.py::test_loading_a_scenario_imports_no_solver_and_no_model",
    "tests/test_sim.py::test_steep_hills_diverge_without_input_bounds_and_not_with_them",
)


@dataclass(frozen=True)
class Module:
    """One core module: the files mutated and the test files run against them."""

    files: tuple[str, ...]
    tests: tuple[str, ...]


_QP_TESTS = ("tests/test_qp.py", "tests/test_constraints.py", "tests/test_backends.py",
             "tests/test_qp_validation.py", "tests/test_exact_tolerance.py", "tests/test_nnls_ldp.py")
_SIM_TESTS = ("tests/test_sim.py", "tests/test_camera_yaw.py", "tests/test_sim_guidance_law.py",
              "tests/test_hardening.py", "tests/test_logs.py", "tests/test_mutants_sim.py")
MODULES = {
    "guidance": Module(("gmt_mpc/guidance.py",), ("tests/test_guidance.py", "tests/test_guidance_contracts.py",
                                                   "tests/test_mutants_core_r7.py")),
    "control": Module(("gmt_mpc/control.py",),
                      ("tests/test_control.py", "tests/test_thrust_eq54.py", "tests/test_attitude_step.py",
                       "tests/test_mutants_core_r7.py")),
    # round seven: the summary and the run's files are also checked by the files of the streamed logs, the
    # CSV stream, the outputs' schema and the CLI (output.py's folder rules); their first runs without them
    # left 224 of output's mutants with no test. Not test_reliability.py: its SIGHUP test fails under mutmut
    "metrics": Module(("gmt_mpc/metrics.py",), ("tests/test_summary_known_log.py", "tests/test_run_output.py",
                                                "tests/test_outputs_schema.py", "tests/test_streamed_logs.py",
                                                "tests/test_mutants_core_r7.py")),
    "output": Module(("gmt_mpc/output.py",), ("tests/test_atomic_write.py", "tests/test_run_output.py",
                                              "tests/test_csv_stream.py", "tests/test_streamed_logs.py",
                                              "tests/test_outputs_schema.py", "tests/test_cli.py",
                                              "tests/test_hardening.py", "tests/test_mutants_core_r7.py",
                                              "tests/test_bad_input_r7.py", "tests/test_output_folder_stops.py")),
    "config": Module(("gmt_mpc/config/*",),
                     ("tests/test_config.py", "tests/test_config_boundaries.py", "tests/test_overrides.py",
                      "tests/test_mutants_core_r7.py", "tests/test_config_huge_int.py",
                      "tests/test_review_r10.py")),
    # the simulator in two work folders (a file added to a folder later would get no test statistics: mutmut
    # collects them once per folder): the guidance and attitude periods and the logs, then the loops and engines
    "sim": Module(tuple(f"gmt_mpc/sim/{f}.py" for f in ("vehicle", "inner", "camera", "record")),
                  (*_SIM_TESTS, "tests/test_streamed_logs.py", "tests/test_csv_stream.py", "tests/test_engines.py",
                   "tests/test_mutants_sim_r7.py", "tests/test_altitude_bounds_shift.py",
                   "tests/test_streamed_log_order.py", "tests/test_mutants_sim_r9.py",
                   "tests/test_guidance_rows_start.py")),
    "sim-loop": Module(tuple(f"gmt_mpc/sim/{f}.py" for f in ("loop", "compiled", "exogenous", "jit")),
                       (*_SIM_TESTS, *(f"tests/test_{f}.py" for f in (
                           "streamed_logs", "csv_stream", "engines", "compiled_alone", "compiled_regions",
                           "compiled_threads", "compiled_driver", "exogenous_blocks", "exogenous_shared",
                           "jit_cache", "mutants_sim_loop", "mutants_sim_loop_simulate", "interrupted_streams",
                           "stops_since", "mutants_sim_loop_r9a", "mutants_sim_loop_r9b", "signal_names",
                           "mutants_sim_loop_r9c", "mutants_sim_loop_r9d", "jit_no_library", "mutants_sim_loop_r10a",
                           "held_whole", "mutants_sim_loop_r10c", "mutants_sim_loop_r10b",
                           "mutants_sim_loop_r10d", "mutants_sim_loop_r10e",
                           "mutants_sim_loop_r10f", "mutants_sim_loop_r10g", "mutants_sim_loop_r10h")))),
    "mpc": Module(("gmt_mpc/mpc.py",),
                  ("tests/test_mpc.py", "tests/test_mpc_contracts.py", "tests/test_mutants_mpc.py", *_QP_TESTS,
                   "tests/test_mutants_core_r7.py")),
    # the solver and its checks; the adapters of the external backends are "qp-backends"
    "qp": Module(tuple(f"gmt_mpc/qp/{f}.py" for f in ("problem", "exact", "kernels", "policy")),
                 (*_QP_TESTS, "tests/test_exact_regions.py", "tests/test_region_kernel.py",
                  "tests/test_exact_soft_phase.py", "tests/test_exact_hot_path.py", "tests/test_mutants_qp.py",
                  "tests/test_mutants_qp_kernels.py", "tests/test_mutants_qp_exact.py",
                  "tests/test_stop_in_a_backend.py", "tests/test_mutants_qp_r8.py",
                  "tests/test_mutants_qp_soft_r8.py")),
    "qp-backends": Module(tuple(f"gmt_mpc/qp/{f}.py" for f in ("base", "registry", "daqp_backend", "osqp_backend",
                                                                "qpsolvers_backend", "casadi_backend")),
                          ("tests/test_backends.py", "tests/test_constraints.py", "tests/test_mutants_qp_backends.py",
                           "tests/test_mutants_qp_backends_r7.py", "tests/test_backend_crossed_bounds.py",
                           "tests/test_backend_equal_bounds.py", "tests/test_library_sigint.py",
                           "tests/test_library_sigint_quiet.py", "tests/test_osqp_interrupted.py")),
}

#: Lines not mutated: CasADi symbol names are labels only (a wrong size fails when the graph is built).
NOT_MUTATED = (r"= ca\.SX\.sym\(", r"ca\.SX\.sym\(n, \d+\) for n in")

#: mutmut's exit codes (mutmut.stats.status_by_exit_code) grouped for the score.
KILLED = {"killed", "timeout", "segfault", "caught by type check", "suspicious"}
NOT_KILLED = {"survived", "no tests"}


def mutmut_config(module: Module, only: tuple[str, ...] = ()) -> dict:
    """The ``[tool.mutmut]`` table of one module's work folder; ``only`` restricts it to some of its files."""
    return {
        "source_paths": ["gmt_mpc"],
        "only_mutate": list(only or module.files),
        "do_not_mutate_patterns": list(NOT_MUTATED),
        # the module's test files are chosen by tests/conftest.py from GMT_MPC_MUTATION_TESTS (see run), not
        # here: mutmut forgets every result when this list changes, and adding a test file kills only more
        "pytest_add_cli_args_test_selection": ["tests"],
        "pytest_add_cli_args": ["-p", "no:cacheprovider", *(a for t in EXCLUDED for a in ("--deselect", t))],
        "use_git_change_detection": False,
        # tests that read the docs (docs/outputs.md is the rendered schema) find them beside the copied tests
        "also_copy": ["docs"],
        # each mutant's tests run in a process forked from one that has only collected the tests: mutmut's
        # default forks from the process that ran the clean tests, whose caches (the compiled engine's graphs)
        # hold unmutated code, so a mutant of the guidance law went unseen by every test of the compiled engine.
        # (Collecting imports the test modules: none of the selected ones builds a solver or a run at import.)
        "process_isolation": "forkserver",
        "forkserver_warmup": "collect",
        # a mutant whose tests take (their clean time + 2 s) x 16 of CPU, or x 8 of wall time (the fork server's
        # limit), is killed as a timeout. mutmut's default allows x 30 (most of a run on a few hanging mutants);
        # x 3 of wall time (round four) stopped survivors at nice 19 on the loaded machine: of qp's 28 timeouts
        # under it, run again under x 8 in round five, 10 survived
        "timeout_multiplier": 8.0,
        "timeout_constant": 2.0,
    }


def prepare(name: str, only: tuple[str, ...] = ()) -> Path:
    """The work folder of a module: links to the package and the tests, and a pyproject with its table.

    ``only`` restricts the module to some of its files; the restriction is kept (``.mutation/<name>/only``)
    for later runs of the module until ``--fresh``."""
    folder = WORK / name
    folder.mkdir(parents=True, exist_ok=True)
    if only:
        (folder / "only").write_text("\n".join(only), encoding="utf-8")
    only = mutated_files(name)
    for link in ("gmt_mpc", "tests", "docs"):
        target = folder / link
        if not target.is_symlink():
            target.symlink_to(ROOT / link)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    project.setdefault("tool", {})["mutmut"] = mutmut_config(MODULES[name], only)
    text = tomli_w.dumps(project)
    path = folder / "pyproject.toml"
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")
    return folder


def mutated_files(name: str) -> tuple[str, ...]:
    """The files of a module that its work folder mutates (all, unless restricted with ``--only``)."""
    only = WORK / name / "only"
    return tuple(only.read_text(encoding="utf-8").split()) if only.exists() else MODULES[name].files


def _mutmut_version() -> str:
    from importlib.metadata import version

    return version("mutmut")


def _write_json(path: Path, data: object) -> None:
    """Write ``data`` as JSON, one key a line (so that git stores a change as a small delta), atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(data, indent=0, sort_keys=True) + "\n", encoding="utf-8")
    part.replace(path)


def save(name: str) -> None:
    """Keep a module's verdicts in the repository (``tools/mutation_state/<name>/``): mutmut's records of each
    file (only ``KEPT``), its test statistics, and this script's records of cheaper runs and samples."""
    mutants = WORK / name / "mutants"
    if not mutants.is_dir():
        return
    out = STATE / f"{name}.part"  # written whole, then put in place of the last
    shutil.rmtree(out, ignore_errors=True)
    for meta in sorted(mutants.rglob("*.py.meta")):
        data = json.loads(meta.read_text(encoding="utf-8"))
        _write_json(out / meta.relative_to(mutants), {k: data[k] for k in KEPT if k in data})
    for path, kept in ((mutants / "mutmut-stats.json", "mutmut-stats.json"), (WORK / name / SKIP_SLOWER, SKIP_SLOWER),
                       (WORK / name / SAMPLES, SAMPLES), (WORK / name / "only", "only")):
        if path.exists():
            (out / kept).write_text(path.read_text(encoding="utf-8"), encoding="utf-8")
    _write_json(out / "mutmut.json", {"mutmut": _mutmut_version()})
    old = STATE / f"{name}.old"  # the last state stays whole until the new one is in place (restore reads it)
    shutil.rmtree(old, ignore_errors=True)
    if (STATE / name).exists():
        (STATE / name).rename(old)
    out.rename(STATE / name)
    shutil.rmtree(old, ignore_errors=True)


def restore(name: str) -> bool:
    """Give a new checkout's work folder the verdicts kept in the repository (:func:`save`), if it has none.

    mutmut then makes the mutants again and keeps each verdict whose function is unchanged (the same hash);
    the functions changed since are tried again. Kept verdicts of another mutmut series (3.10, 3.11) are not
    restored (its mutants may be numbered differently). Returns whether anything was restored."""
    kept = STATE / name if (STATE / name).exists() else STATE / f"{name}.old"  # a save stopped between renames
    mutants = WORK / name / "mutants"
    if not (kept / "mutmut.json").exists() or mutants.exists():
        return False
    version = json.loads((kept / "mutmut.json").read_text(encoding="utf-8"))["mutmut"]
    if version.split(".")[:2] != _mutmut_version().split(".")[:2]:  # a release series numbers its mutants alike
        print(f"{name}: the kept verdicts are mutmut {version}'s, this is {_mutmut_version()}: not restored "
              "(the run starts again)", file=sys.stderr)
        return False
    for meta in sorted(kept.rglob("*.py.meta")):
        data = json.loads(meta.read_text(encoding="utf-8"))
        _write_json(mutants / meta.relative_to(kept), {"source_span_by_key": {}, "removed_span_by_key": {}, **data})
    for path, target in (("mutmut-stats.json", mutants / "mutmut-stats.json"), (SKIP_SLOWER, WORK / name / SKIP_SLOWER),
                         (SAMPLES, WORK / name / SAMPLES), ("only", WORK / name / "only")):
        if (kept / path).exists():
            target.write_text((kept / path).read_text(encoding="utf-8"), encoding="utf-8")
    print(f"{name}: restored the verdicts kept in {kept}", flush=True)
    return True


def results(name: str) -> dict[str, str]:
    """Every mutant of a module tried so far, by name, with mutmut's status for it."""
    from mutmut.stats import status_by_exit_code

    out: dict[str, str] = {}
    for meta in sorted((WORK / name / "mutants").rglob("*.py.meta")):
        data = json.loads(meta.read_text(encoding="utf-8"))
        for key, code in data.get("exit_code_by_key", {}).items():
            out[key] = status_by_exit_code[code]
    return out


def _function(key: str) -> str:
    """The mangled function name of a mutant (``gmt_mpc.qp.exact.xǁExactSolverǁsolve__mutmut_3`` ->
    ``xǁExactSolverǁsolve``), as mutmut's records key the functions' hashes."""
    return key.rsplit("__mutmut_", 1)[0].rsplit(".", 1)[1]


def stale(name: str) -> set[str]:
    """The mutants with a verdict whose function has changed since (its hash in mutmut's record is not the
    current source's, or the function is gone): their next run tries them again, and the score leaves them
    out. mutmut hashes each function as it makes the mutants; this hashes the current files the same way."""
    from mutmut.mutation.file_mutation import mutate_file_contents
    from mutmut.utils.file_utils import change_cwd

    folder = prepare(name)
    out: set[str] = set()
    with change_cwd(folder):  # mutmut reads its configuration from the work folder
        for meta in sorted((folder / "mutants").rglob("*.py.meta")):
            rel = meta.relative_to(folder / "mutants").with_suffix("")
            src = ROOT / rel
            now = (mutate_file_contents(str(rel), src.read_text(encoding="utf-8")).hash_by_function_name
                   if src.exists() else {})
            data = json.loads(meta.read_text(encoding="utf-8"))
            kept = data.get("hash_by_function_name", {})
            out |= {k for k, c in data.get("exit_code_by_key", {}).items()
                    if c is not None and kept.get(_function(k)) != now.get(_function(k))}
    return out


def current(name: str) -> dict[str, str]:
    """:func:`results`, with the verdicts of changed functions (:func:`stale`) as ``"stale"`` (not tried)."""
    old = stale(name)
    return {k: "stale" if k in old else s for k, s in results(name).items()}


def run(name: str, max_children: int, mutants: list[str] | None = None, only: tuple[str, ...] = (),
        skip_slower: float | None = None) -> int:
    """Run (or resume) mutmut on one module, or only on the named ``mutants`` or the files ``only``; its
    output goes to ``.mutation/<name>/run.log``.

    Each mutant's tests run fastest first (``tests/conftest.py``, from mutmut's statistics); ``skip_slower``
    (seconds) skips those slower than that in the clean run, a cheaper selection whose kills are a lower bound
    (each mutant so tried is listed in ``.mutation/<name>/skip_slower.json`` with the limit)."""
    folder = prepare(name, only)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               GMT_MPC_HYPOTHESIS_PROFILE="mutation",
               GMT_MPC_MUTATION_TESTS=",".join(Path(t).name for t in MODULES[name].tests if (ROOT / t).exists()),
               GMT_MPC_MUTATION_DURATIONS=str(folder / "mutants" / "mutmut-stats.json"),
               GMT_MPC_MUTATION_PRELOAD="1")  # the fork server loads Numba's kernels once (tests/conftest.py)
    env.pop("GMT_MPC_MUTATION_SKIP_SLOWER", None)
    before = set(tried(name))
    if skip_slower is not None:
        env["GMT_MPC_MUTATION_SKIP_SLOWER"] = str(skip_slower)
    with open(folder / "run.log", "a", encoding="utf-8") as log:
        proc = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children),
                               *(mutants or [])],
                              cwd=folder, env=env, stdout=log, stderr=subprocess.STDOUT, check=False)
    rerun = mutants if proc.returncode == 0 else ()  # named mutants tried again (all of them, if mutmut finished)
    now = {k for k in tried(name) if k not in before or any(fnmatch.fnmatch(k, m) for m in rerun or ())}
    limits = skipped_slower(name)
    limits.update(dict.fromkeys(now, skip_slower))
    limits = {k: v for k, v in limits.items() if v is not None}  # a mutant tried again with every test
    if limits or (WORK / name / SKIP_SLOWER).exists():
        (WORK / name / SKIP_SLOWER).write_text(json.dumps(limits, indent=1, sort_keys=True), encoding="utf-8")
    return proc.returncode


def tried(name: str) -> list[str]:
    """The mutants of a module that have a verdict (killed or not)."""
    return [k for k, s in results(name).items() if s in KILLED | NOT_KILLED]


def draw(name: str, size: int, seed: int, patterns: list[str] | None) -> list[str]:
    """``size`` of a module's untried mutants (matching ``patterns``, if given), uniformly at random; the draw
    is appended to ``.mutation/<name>/samples.json`` (with how many it was drawn from)."""
    untried = sorted(k for k, s in results(name).items() if s not in KILLED | NOT_KILLED
                     and (not patterns or any(fnmatch.fnmatch(k, p) for p in patterns)))
    chosen = sorted(random.Random(seed).sample(untried, min(size, len(untried))))
    path = WORK / name / SAMPLES
    draws = json.loads(path.read_text(encoding="utf-8")) if path.exists() else []
    draws.append({"seed": seed, "patterns": patterns or [], "drawn_from": len(untried), "mutants": chosen})
    path.write_text(json.dumps(draws, indent=1), encoding="utf-8")
    return chosen


def sample_scores(name: str, statuses: dict[str, str]) -> list[str]:
    """One line per recorded draw: its verdicts so far (``statuses``, :func:`current`'s) and the kill rate's
    95 % Wilson interval, the estimate for the mutants it was drawn from."""
    path = WORK / name / SAMPLES
    same = equivalent()
    lines = []
    for d in json.loads(path.read_text(encoding="utf-8")) if path.exists() else []:
        tried = [k for k in d["mutants"] if statuses.get(k) in KILLED | NOT_KILLED and k not in same]
        left = sum(statuses.get(k) not in KILLED | NOT_KILLED for k in d["mutants"])
        killed = sum(statuses[k] in KILLED for k in tried)
        n = len(tried)
        if not n:
            continue
        p = killed / n
        ci = binomtest(killed, n).proportion_ci(0.95, method="wilson")
        lines.append(f"{name}: sample (seed {d['seed']}{', ' + ' '.join(d['patterns']) if d['patterns'] else ''}) of "
                     f"{len(d['mutants'])} of {d['drawn_from']} untried: {n} tried, {killed} killed ({p:.1%}; 95 % "
                     f"interval {ci.low:.1%} - {ci.high:.1%})"
                     + (f"; {left} of the draw not tried yet (reset or gone): the estimate is over the others"
                        if left else ""))
    return lines


def skipped_slower(name: str) -> dict[str, float | None]:
    """The mutants of a module last tried with the cheaper selection (``--skip-slower``), with its limit."""
    path = WORK / name / SKIP_SLOWER
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


def verify(name: str, keys: list[str], skip_slower: float | None, files: list[str] | None = None) -> dict[str, bool]:
    """Run each named mutant by hand (``MUTANT_UNDER_TEST``) against the current tests that cover its function
    in mutmut's statistics, slow ones included (fastest first, new ones first of all; or against every test of
    the test ``files``), and record a failure as a kill in mutmut's results (a quicker ``--survivors`` after
    adding tests; not while mutmut runs in the folder). Returns ``{mutant: killed}``."""
    from mutmut.stats import status_by_exit_code

    folder = WORK / name / "mutants"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               GMT_MPC_HYPOTHESIS_PROFILE="mutation", PYTHONPATH=str(folder),
               GMT_MPC_MUTATION_TESTS=",".join(Path(t).name for t in files or MODULES[name].tests
                                               if (ROOT / "tests" / Path(t).name).exists()),
               GMT_MPC_MUTATION_DURATIONS=str(folder / "mutmut-stats.json"), GMT_MPC_MUTATION_PRELOAD="1")
    if skip_slower is not None:
        env["GMT_MPC_MUTATION_SKIP_SLOWER"] = str(skip_slower)
    cli = mutmut_config(MODULES[name])["pytest_add_cli_args"]

    covering = {} if files else json.loads((folder / "mutmut-stats.json").read_text(encoding="utf-8"))[
        "tests_by_mangled_function_name"]

    def tests(mutant: str) -> int:
        chosen = sorted(covering.get(mutant.rsplit("__mutmut_", 1)[0], ())) if mutant and covering else ["tests"]
        if not chosen:  # no test reaches the function: nothing can kill the mutant
            return 0
        return subprocess.run([sys.executable, "-P", "-m", "pytest", "-x", "-q", *cli, *chosen], cwd=ROOT,
                              env=dict(env, MUTANT_UNDER_TEST=mutant), capture_output=True, check=False).returncode

    # the work folder holds the code as mutmut last copied it: the current tests must pass on it unmutated,
    # else a failure would be the code's age, not the mutant
    if keys and tests("") != 0:
        print(f"{name}: the current tests fail on the work folder's unmutated copy (older code): run mutmut on "
              "the module first; nothing recorded", file=sys.stderr)
        return {}
    out = {}
    for key in keys:
        code = tests(key)
        out[key] = status_by_exit_code[code] == "killed"
        if out[key]:
            for meta in folder.rglob("*.py.meta"):
                data = json.loads(meta.read_text(encoding="utf-8"))
                if key in data.get("exit_code_by_key", {}):
                    data["exit_code_by_key"][key] = 1
                    meta.write_text(json.dumps(data, indent=4), encoding="utf-8")
        print(f"{name}: {key} {'killed' if out[key] else 'not killed'} (by hand)", flush=True)
    return out


def equivalent() -> dict[str, str]:
    """The surviving mutants read and found equivalent (``tools/mutation_equivalent.toml``), with the reason."""
    data = tomllib.loads(EQUIVALENT.read_text(encoding="utf-8")) if EQUIVALENT.exists() else {}
    return {key: group["reason"] for groups in data.values() for group in groups for key in group["mutants"]}


def score(statuses: dict[str, str], same: Iterable[str] = ()) -> tuple[int, int, int, float]:
    """``(killed, tried, equivalent, killed / (tried - equivalent))``; mutants not yet checked are left out,
    and ``same`` (the equivalent mutants) counts only among the survivors."""
    tried = [s for s in statuses.values() if s in KILLED | NOT_KILLED]
    killed = sum(s in KILLED for s in tried)
    eq = sum(statuses.get(key) in NOT_KILLED for key in same)
    return killed, len(tried), eq, (killed / (len(tried) - eq) if len(tried) > eq else float("nan"))


def commit(name: str) -> str:
    """The git commit at which mutmut last collected the module's test statistics (short hash)."""
    path = WORK / name / "mutants" / "mutmut-stats.json"
    return json.loads(path.read_text(encoding="utf-8")).get("git_commit", "?")[:7] if path.exists() else "?"


def report(names: list[str], diffs: bool) -> str:
    """A markdown table of the scores, then each module's survivors that are not listed as equivalent (with
    their diffs if asked)."""
    lines = ["| module | files | mutants | killed | survived | equivalent | not yet tried | score | commit |",
             "|---|---|---|---|---|---|---|---|---|"]
    same = equivalent()
    survivors: list[tuple[str, str, str]] = []
    total = [0, 0, 0]
    notes = []
    by_name = {name: current(name) for name in names}  # current() hashes every mutated file: once per module
    for name, statuses in by_name.items():
        if not statuses:  # never run
            continue
        changed = sum(s == "stale" for s in statuses.values())
        if changed:
            notes.append(f"\n{name}: {changed} verdicts are for functions changed since (counted as not yet tried: "
                         "the next run tries them again)")
        killed, tried, eq, frac = score(statuses, same)
        total = [total[0] + killed, total[1] + tried, total[2] + eq]
        pending = sum(s not in KILLED | NOT_KILLED for s in statuses.values())
        files = ", ".join(f.removeprefix("gmt_mpc/") for f in mutated_files(name))
        lines.append(f"| {name} | {files} | {len(statuses)} | {killed} | {tried - killed} | {eq} | {pending} | "
                     f"{frac:.1%} | {commit(name)} |")
        survivors += [(name, key, s) for key, s in sorted(statuses.items()) if s in NOT_KILLED and key not in same]
    if total[1] > total[2]:
        lines.append(f"| **all** | | | {total[0]} | {total[1] - total[0]} | {total[2]} | | "
                     f"{total[0] / (total[1] - total[2]):.1%} | |")
    lines += notes
    for name in names:
        limits = skipped_slower(name)
        if limits:
            lines.append(f"\n{name}: {len(limits)} of the tried mutants ran without their tests slower than "
                         f"{', '.join(f'{v:g}' for v in sorted(set(limits.values())))} s (--skip-slower): "
                         "its score is a lower bound")
    for name in names:
        lines += sample_scores(name, by_name[name])
    lines += ["", "Survivors not listed as equivalent:"]
    for name, key, status in survivors:
        lines.append(f"- {name}: `{key}` ({status})")
        if diffs:
            shown = subprocess.run([sys.executable, "-m", "mutmut", "show", key], cwd=WORK / name,
                                   capture_output=True, text=True, check=False).stdout
            lines += ["  ```diff", *("  " + d for d in shown.splitlines()), "  ```"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the named modules (default: all core modules) and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", choices=[*MODULES, []], metavar="module",
                        help=f"core modules to run (default: all of {', '.join(MODULES)})")
    parser.add_argument("--report", action="store_true", help="only print the table and the survivors")
    parser.add_argument("--diffs", action="store_true", help="print each survivor's diff")
    parser.add_argument("--fresh", action="store_true", help="forget earlier results and start again")
    parser.add_argument("--save", action="store_true",
                        help=f"only keep the verdicts in {STATE.relative_to(ROOT)} (done after every run)")
    parser.add_argument("--survivors", action="store_true",
                        help="run only the survivors not listed as equivalent again (after adding tests: mutmut "
                             "does not retry them itself)")
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutmut workers (default 1)")
    parser.add_argument("--mutants", nargs="+", metavar="PATTERN",
                        help="run only the mutants whose names match (fnmatch), e.g. 'gmt_mpc.sim.vehicle.*', "
                             "first or again")
    parser.add_argument("--only", nargs="+", default=(), metavar="FILE",
                        help="mutate only these files of the module (e.g. gmt_mpc/sim/loop.py), when time is short")
    parser.add_argument("--refresh-stats", action="store_true",
                        help="collect mutmut's test statistics again, keeping the verdicts: mutmut collects them once "
                             "per work folder and later adds only new tests, so a function added or changed since is "
                             "mapped to too few tests (its survivors may then be run again with --survivors)")
    parser.add_argument("--verify", nargs="*", metavar="TEST_FILE",
                        help="run the survivors not listed as equivalent against the current tests that cover "
                             "their functions, slow ones included (or every test of these test files) by hand and "
                             "record the kills (quicker than --survivors; not while mutmut runs on the module)")
    parser.add_argument("--sample", type=int, metavar="N",
                        help="run N of the untried mutants (of those matching --mutants, if given), drawn uniformly "
                             "at random: a sampling plan when the whole does not fit (recorded in samples.json)")
    parser.add_argument("--seed", type=int, default=0, help="the seed of --sample's draw (default 0)")
    parser.add_argument("--skip-slower", type=float, metavar="SECONDS",
                        help="skip each mutant's tests that took longer than this in the clean run: a cheaper "
                             "selection whose score is a lower bound (docs/testing.md, the sampling plan)")
    args = parser.parse_args(argv)
    names = args.modules or list(MODULES)
    for name in names:
        if not args.fresh:
            restore(name)
    if args.save:
        for name in names:
            save(name)
        return 0
    if not args.report:
        for name in names:
            if args.fresh:
                shutil.rmtree(WORK / name / "mutants", ignore_errors=True)
                (WORK / name / "only").unlink(missing_ok=True)
                (WORK / name / SKIP_SLOWER).unlink(missing_ok=True)
                (WORK / name / SAMPLES).unlink(missing_ok=True)
            if args.refresh_stats:
                (WORK / name / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
            same = equivalent()
            again = (sorted(k for k, st in results(name).items() if st in NOT_KILLED and k not in same)
                     if args.survivors else args.mutants)
            if args.survivors and not again:
                continue
            if args.verify is not None:
                verify(name, [k for k, st in sorted(results(name).items()) if st in NOT_KILLED and k not in same
                              and (not args.mutants or any(fnmatch.fnmatch(k, m) for m in args.mutants))],
                       args.skip_slower, args.verify)
                save(name)
                continue
            if args.sample:
                again = draw(name, args.sample, args.seed, args.mutants)
                if not again:
                    continue
            print(f"{name}: running mutmut (log: {WORK / name / 'run.log'})", flush=True)
            code = run(name, args.max_children, again, tuple(args.only), args.skip_slower)
            if code == 0 or not args.fresh:  # a stopped --fresh run holds part of the verdicts only: not kept
                save(name)
            if code:
                print(f"{name}: mutmut exited with {code}; see the log", file=sys.stderr)
    print(report(names, args.diffs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
