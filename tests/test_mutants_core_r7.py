"""Behaviours of guidance, control, metrics, output, config and mpc that their mutation runs of round seven
(tools/mutation.py, mutmut 3.10) found untested. Each test states the behaviour independently of the code: a
hand-derived value, a property, or the exact message a user reads."""

import dataclasses
import errno
import fcntl
import json
import math
import os
import re
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest

import gmt_mpc
from gmt_mpc import ErrorModel, LinearMPC, build, config, metrics, output
from gmt_mpc import guidance as gd
from gmt_mpc.config import sources
from gmt_mpc.config.schema import NMPC
from gmt_mpc.control import FeedbackLinearisation, attitude_step
from gmt_mpc.errors import ConfigError, LemmaWarning, OutputError, ParameterError, ParameterTypeError
from gmt_mpc.models import quadrotor as qm
from gmt_mpc.nmpc import Outcome
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, SimResult, VehicleLog

# --- guidance ---------------------------------------------------------------------------------------------

_PACKAGE = os.path.dirname(os.path.abspath(gmt_mpc.__file__)) + os.sep


def _outside_package(frame):
    """The innermost frame, from ``frame`` outwards, whose code is not in gmt_mpc's folder."""
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE):
        frame = frame.f_back
    return frame


@pytest.fixture
def warn_targets(monkeypatch):
    """Records, for each ``warnings.warn`` call, whether its ``stacklevel`` names the first frame outside the
    package (the user's call), as guidance's docstring promises; the warning itself is not issued."""
    seen = []

    def spy(message, category=None, stacklevel=1, **kwargs):
        target = sys._getframe(stacklevel)  # stacklevel 1 is warn's caller, sys._getframe(1) here
        seen.append((str(message), category, target is _outside_package(sys._getframe(1))))

    monkeypatch.setattr(warnings, "warn", spy)
    return seen


def test_the_lemma1_warning_points_at_the_first_frame_outside_the_package(warn_targets):
    L_C = gd.critical_region(2.0, gd.ErrorBounds())
    gd.z0_offset(0.0, 2.8, L_C)  # called from here
    nominal = config.load("paper-nominal")
    build.z0_above_target_m(nominal, warn=True)  # through build (in the package): still here
    assert [(c, at_user) for _, c, at_user in warn_targets] == [(LemmaWarning, True), (LemmaWarning, True)]


def test_the_lemma1_warning_says_how_to_silence_it_and_each_way_works():
    L_C = gd.critical_region(2.0, gd.ErrorBounds())
    with pytest.warns(LemmaWarning) as record:
        gd.z0_offset(0.0, 2.8, L_C, name="guidance.dz0_m")
    (message,) = [str(w.message) for w in record]
    assert message == (
        "guidance.dz0_m (2.8) is below L_C (3 m): z_0 breaks Lemma 1 (z_0 >= L_C + z_mt); the sufficient "
        "condition of Lemma 3 is then not guaranteed. To silence it: say why in the scenario's description "
        "(mention 'Lemma 1'), or set guidance.z0_mode = \"lemma1\", or "
        "warnings.filterwarnings(\"ignore\", category=gmt_mpc.errors.LemmaWarning)")
    # each of the three ways, read from the message, silences build.check's warning
    mention = re.search(r"\(mention '([^']+)'\)", message).group(1)
    key, value = re.search(r"or set (\S+) = \"(\w+)\", or", message).groups()
    code = re.search(r", or (warnings\.filterwarnings\(.*\))$", message).group(1)
    nominal = config.load("paper-nominal")
    loud = config.load("paper-nominal", ["description=no reason given"])
    with pytest.warns(LemmaWarning):
        build.check(loud)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        build.check(config.load("paper-nominal", [f"description=breaks {mention} on purpose"]))
        build.check(config.load("paper-nominal", ["description=no reason given", f"{key}={value}"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        exec(code, {"warnings": warnings, "gmt_mpc": gmt_mpc})  # the filter it gives, put first
        build.check(loud)
    assert nominal.guidance.z0_mode != value  # the bundled scenario is in the mode the advice changes


def test_the_reference_filter_refuses_a_state_of_the_wrong_length():
    f = gd.ReferenceFilter(0.9, 0.1, order=3)
    assert len(f.advance([0.0, 0.0, 0.0], 1.0)) == 3
    for wrong in ([0.0, 0.0], [0.0, 0.0, 0.0, 0.0]):
        with pytest.raises(ValueError, match=r"zip\(\) argument 2 is (shorter|longer) than argument 1"):
            f.advance(wrong, 1.0)


# --- control ----------------------------------------------------------------------------------------------


def test_a_free_fall_demand_beyond_the_vertical_gives_a_quarter_turn_not_the_tilt_limit():
    """In free fall (a_z = -g) a horizontal demand needs the thrust horizontal: phi_r or theta_r = -pi/2 exactly
    (eq. 54, asin(-1)); with tilt limits above pi/2 (allowed: the rule is > 0) nothing clips it. The sine's
    quotient rounds to just below -1 for some headings: asin would give NaN there, and the clip to [-1, 1] keeps
    it -pi/2 (asin's slope at -1 is infinite: a rounding of 1e-16 in the sine moves the angle by 2e-8)."""
    params = qm.QuadrotorParams(attitude_limits=(2.0, 2.0, math.pi))
    fl = FeedbackLinearisation(params)
    r = 50.0
    for psi in np.linspace(-3.0, 3.0, 61):
        # a_des against the body's y axis (phi) and against its x axis (theta), heading psi
        phi_r = float(fl.attitude_reference([-r * math.sin(psi), r * math.cos(psi), -params.g], psi)[0])
        theta_r = float(fl.attitude_reference([-r * math.cos(psi), -r * math.sin(psi), -params.g], psi)[1])
        assert phi_r == pytest.approx(-math.pi / 2, abs=1e-7), psi
        assert theta_r == pytest.approx(-math.pi / 2, abs=1e-7), psi


def test_the_control_functions_errors_name_them():
    """CasADi's error for a wrong call names the Function: each is named after what it computes."""
    params = qm.QuadrotorParams()
    fl = FeedbackLinearisation(params)
    step = attitude_step(params, LinearMPC(ErrorModel(0.01, "exact"), P=20, N=5, Q=[1e4, 10.0, 1e3], R=0.1))
    for fn, name in ((fl.attitude_inputs, "fl_attitude"), (fl.thrust, "fl_thrust"),
                     (fl.attitude_reference, "fl_reference"), (fl.motors, "mixing_inverse"),
                     (step, "attitude_step")):
        with pytest.raises(RuntimeError, match=rf"^Error in Function::call for '{name}' \[SXFunction\]"):
            fn(*[0.0] * (fn.n_in() + 1))


# --- metrics ----------------------------------------------------------------------------------------------


def _known_log(control=None, guidance=None, n_c=8, n_g=8):
    """A vehicle log of zeros with the given columns (name: values); nlp_status NONE unless given."""
    c = np.zeros((n_c, len(CONTROL_COLUMNS)))
    g = np.zeros((n_g, len(GUIDANCE_COLUMNS)))
    g[:, GUIDANCE_COLUMNS.index("nlp_status")] = Outcome.NONE
    for table, columns, values in ((c, CONTROL_COLUMNS, control or {}), (g, GUIDANCE_COLUMNS, guidance or {})):
        for name, column in values.items():
            table[:, columns.index(name)] = column
    return VehicleLog(c, g)


def _percentile(values, q):
    """numpy's default (linear) percentile by hand: interpolate the sorted values at index q / 100 (n - 1)."""
    s = sorted(values)
    i = q / 100 * (len(s) - 1)
    lo = math.floor(i)
    return s[lo] + (i - lo) * (s[min(lo + 1, len(s) - 1)] - s[lo])


NLP_STATUS = [Outcome.NONE, Outcome.OK, Outcome.RECOVERED, Outcome.LATE, Outcome.FAILED, Outcome.FAILED,
              Outcome.LATE_SAFE, Outcome.FAILED_SAFE]
NLP_US = [0.0, 100.0, 400.0, 5000.0, 300.0, 6000.0, 200.0, 150.0]  # the vehicle without an NLP logs 0
NLP_ITER = [0, 5, 12, 40, 30, 50, 25, 6]


def test_the_footprint_margin_altitude_above_z0_and_nlp_figures_of_a_known_log():
    log = _known_log(
        control={"c_x": [0.2, -0.5, 1.4, 0.0, 0.3, -0.9, 0.1, 0.6], "c_y": [0.1, 0.7, 0.2, -1.1, 0.0, 0.4, -0.2, 0.3]},
        guidance={"z_hat": [5.0, 4.5, 6.25, 3.5, 4.0, 4.0, 5.0, 3.0], "z_0": [3.0] * 8,
                  "nlp_status": NLP_STATUS, "nlp_us": NLP_US, "nlp_iter": NLP_ITER})
    s = metrics.vehicle_summary(log, np.arange(8) * 0.01)
    assert s["footprint_margin_min"] == pytest.approx(1.0 - 1.4, abs=1e-15)  # step 2: c_x = 1.4, outside
    above = [2.0, 1.5, 3.25, 0.5, 1.0, 1.0, 2.0, 0.0]
    assert s["z_above_z0_mean"] == sum(above) / 8 == 1.40625
    assert s["z_above_z0_max"] == 3.25
    # every step with an NLP (status >= OK: 7 of the 8) counts, whatever its outcome
    assert s["nlp_solves"] == 7
    solved_us = NLP_US[1:]  # sorted: 100 150 200 300 400 5000 6000; iterations 5 6 12 25 30 40 50
    assert s["nlp_solve_us"] == {"median": 300.0, "p95": pytest.approx(_percentile(solved_us, 95), rel=1e-12),
                                 "p99": pytest.approx(_percentile(solved_us, 99), rel=1e-12), "max": 6000.0}
    assert _percentile(solved_us, 95) == pytest.approx(5700.0) and _percentile(solved_us, 99) == pytest.approx(5940.0)
    assert s["nlp_iterations"] == {"median": 25.0, "max": 50}
    assert s["nlp_failures"] == 3  # FAILED twice, FAILED_SAFE
    assert s["nlp_deadline_misses"] == 2  # LATE, LATE_SAFE
    assert s["nlp_recovered"] == 1
    assert s["nlp_safe_inputs"] == 2  # LATE_SAFE, FAILED_SAFE


def test_the_footprint_margin_is_floored_and_a_log_without_rows_gives_none():
    log = _known_log(control={"c_x": [0.0, 40.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]})  # 40 half-sides out: 1 - 40
    assert metrics.vehicle_summary(log, np.arange(8) * 0.01)["footprint_margin_min"] == metrics.MARGIN_FLOOR == -10.0
    s = metrics.vehicle_summary(_known_log(n_c=0, n_g=0), np.zeros(0))
    assert s["footprint_margin_min"] is None
    assert (s["z_above_z0_mean"], s["z_above_z0_max"], s["nlp_solves"]) == (None, None, 0)
    assert s["nlp_solve_us"] == {"median": None, "p95": None, "p99": None, "max": None}
    assert s["nlp_iterations"] == {"median": None, "max": None}


def test_true_errors_by_hand():
    log = _known_log(control={"x": [1.0, 2.0, -1.0, 0.5], "y": [0.0, -3.0, 1.0, 2.0]}, n_c=4)
    target = np.array([[0.5, 0.0], [1.0, 0.5], [1.0, 1.0], [0.5, 1.0]])
    ex, ey = [0.5, 1.0, -2.0, 0.0], [0.0, -3.5, 0.0, 1.0]
    rms = math.sqrt(sum(a * a + b * b for a, b in zip(ex, ey, strict=True)) / 4)
    assert metrics.true_errors(log, target) == {"max_abs_ex_true": 2.0, "max_abs_ey_true": 3.5,
                                                 "rms_exy_true": pytest.approx(rms, rel=1e-15)}
    assert metrics.true_errors(_known_log(n_c=0), np.zeros((0, 2))) == {
        "max_abs_ex_true": None, "max_abs_ey_true": None, "rms_exy_true": None}


class _Exo:
    """The two sequences summarise reads, on a 100 Hz control grid: times and the target's true state."""

    n_c = 32

    @staticmethod
    def t_at(steps):
        return np.asarray(steps) * 0.01

    @staticmethod
    def target_at(steps):
        out = np.zeros((len(steps), 6))
        out[:, 2], out[:, 4] = 1.0, -2.0  # x = 1, y = -2
        return out


def test_summarise_a_known_result():
    """The run-level fields from a hand-made result: 16 control steps, every 2nd logged, no wall time."""
    sc = config.load("paper-nominal")
    log = _known_log(control={"in_view": [1, 1, 0, 1, 1, 1, 1, 1], "x": [1.0] * 8, "y": [-2.0] * 7 + [1.0]})
    result = SimResult(scenario=sc, exo=_Exo(), vehicles={"proposed": log}, steps=16, sim_wall_s=0.0,
                       notes=["a note"], engine="compiled", log_stride=2, python_qp_steps=3, compiled_c=True)
    s = metrics.summarise(result)
    assert s["simulated_s"] == 0.16 and s["complete"] is False
    assert s["notes"] == ["a note"] and s["realtime_factor"] is None  # no wall time: no factor
    assert (s["engine"], s["python_qp_steps"], s["compiled_c"]) == ("compiled", 3, True)
    assert s["control_log_hz"] == 50.0  # 100 Hz, every 2nd step kept
    v = s["vehicles"]["proposed"]
    assert v["first_loss_s"] == 0.04  # logged row 2 is control step 4
    assert (v["max_abs_ex_true"], v["max_abs_ey_true"]) == (0.0, 3.0)


# --- output -----------------------------------------------------------------------------------------------


def test_folder_path_refuses_what_names_no_folder_of_its_own(tmp_path):
    assert output.folder_path("out", "runs/x") == Path("runs/x")
    assert output.folder_path("out", tmp_path / "a") == tmp_path / "a"  # a PathLike
    with pytest.raises(ParameterTypeError, match=r"^out \(3\) must be a path$"):
        output.folder_path("out", 3)
    for bad in ("", ".", "..", "/", "a/..", "a\0b"):
        with pytest.raises(ParameterError) as info:
            output.folder_path("out", bad)
        assert str(info.value) == (f"out ({bad!r}) must name a folder of its own, e.g. runs/x "
                                   "(not '', '.', '..' or '/')")


def test_output_file_names_a_file_with_its_suffix_and_makes_its_folder(tmp_path):
    path = output.output_file("plot", tmp_path / "new" / "f.PNG", ".png")  # the suffix in any case
    assert path == tmp_path / "new" / "f.PNG" and (tmp_path / "new").is_dir() and not path.exists()
    assert output.output_file("log", tmp_path / "g.anything") == tmp_path / "g.anything"  # no suffix asked
    for bad in ("", ".", "..", "x/.."):
        with pytest.raises(ParameterError) as info:
            output.output_file("plot", bad)
        assert str(info.value) == f"plot ({bad!r}) must name a file"
    with pytest.raises(ParameterError) as info:
        output.output_file("plot", tmp_path / "f.jpg", ".png")
    assert str(info.value) == f"plot ({str(tmp_path / 'f.jpg')!r}) must end in .png"
    with pytest.raises(OutputError) as info:
        output.output_file("plot", tmp_path / "new")
    assert str(info.value) == f"plot ({str(tmp_path / 'new')!r}) is a folder; give a file name"


def test_make_folder_says_what_is_in_the_way(tmp_path, monkeypatch):
    assert output.make_folder("out", tmp_path / "a" / "b") is True and (tmp_path / "a" / "b").is_dir()
    assert output.make_folder("out", tmp_path / "a" / "b") is False  # already there
    (tmp_path / "file").write_text("x")
    (tmp_path / "to-a").symlink_to(tmp_path / "a")
    (tmp_path / "dangling").symlink_to(tmp_path / "nothing")
    assert output.make_folder("out", tmp_path / "to-a") is False  # a link to a folder is a folder
    cases = ((tmp_path / "file", "exists and is not a folder"),
             (tmp_path / "dangling", "exists and is a dangling symbolic link"),
             (tmp_path / "file" / "sub", ": a part of the path is not a folder"))
    for path, says in cases:
        with pytest.raises(OutputError) as info:
            output.make_folder("out", path)
        assert str(info.value) == f"out {str(path)!r}{'' if says[0] == ':' else ' '}{says}"

    def read_only(self, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(self))

    monkeypatch.setattr(Path, "mkdir", read_only)
    with pytest.raises(OutputError) as info:
        output.make_folder("out", tmp_path / "ro")
    assert str(info.value) == f"out {str(tmp_path / 'ro')!r} cannot be created: Read-only file system"
    # made meanwhile by another process: not created here; a file made meanwhile is in the way
    raced = tmp_path / "raced"

    def made_meanwhile(self, *args, **kwargs):
        os.mkdir(self) if self.name == "raced" else self.write_text("x")
        raise FileExistsError(errno.EEXIST, "File exists", str(self))

    monkeypatch.setattr(Path, "mkdir", made_meanwhile)
    assert output.make_folder("out", raced) is False and raced.is_dir()
    with pytest.raises(OutputError) as info:
        output.make_folder("out", tmp_path / "raced-file")
    assert str(info.value) == f"out {str(tmp_path / 'raced-file')!r}: a part of the path is not a folder"


def _locked(path):
    """Whether another open of ``path`` finds it locked (flock locks are per open file: this process too)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def test_hold_locks_the_folder_until_release_which_removes_it_if_made_and_empty(tmp_path):
    held = output.hold("out", tmp_path / "made")
    assert held.created is True and held.note is None and _locked(tmp_path / "made")
    assert output.hold("out", tmp_path / "made") is None  # held: not given twice
    with held as same:
        assert same is held
    assert held.fd is None and not (tmp_path / "made").exists() and not _locked(tmp_path)
    (tmp_path / "old").mkdir()
    with output.hold("out", tmp_path / "old") as kept:
        assert kept.created is False and _locked(tmp_path / "old")
    assert (tmp_path / "old").is_dir() and not _locked(tmp_path / "old")  # not made here: kept
    with output.hold("out", tmp_path / "full") as full:
        (tmp_path / "full" / "f").write_text("x")
    assert full.fd is None and (tmp_path / "full" / "f").exists()  # made here but not empty: kept
    full.release()  # twice is harmless
    assert os.listdir(tmp_path / "full") == ["f"]  # the writability probe left nothing


def test_hold_says_why_a_folder_cannot_be_held(tmp_path, monkeypatch):
    real_open, real_flock = os.open, fcntl.flock
    closed = []
    monkeypatch.setattr(os, "close", lambda fd, close=os.close: (closed.append(fd), close(fd)))

    def no_open(path, *args):
        raise OSError(errno.EMFILE, "Too many open files")

    monkeypatch.setattr(os, "open", no_open)
    with pytest.raises(OutputError) as info:
        output.hold("out", tmp_path / "a")
    assert str(info.value) == f"out {str(tmp_path / 'a')!r} cannot be opened: Too many open files"
    monkeypatch.setattr(os, "open", real_open)

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    with pytest.raises(OutputError) as info:
        output.hold("out", tmp_path / "b")
    assert str(info.value) == f"out {str(tmp_path / 'b')!r} cannot be locked: No locks available"
    assert closed  # its descriptor closed
    for code in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):  # held elsewhere: None, no error

        def busy(fd, op, code=code):
            raise OSError(code, os.strerror(code))

        monkeypatch.setattr(fcntl, "flock", busy)
        assert output.hold("out", tmp_path / "c") is None
    monkeypatch.setattr(fcntl, "flock", real_flock)

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "TemporaryFile", read_only)
    with pytest.raises(OutputError) as info:
        output.hold("out", tmp_path / "d")
    assert str(info.value) == f"out {str(tmp_path / 'd')!r} is not writable: Read-only file system"
    assert not (tmp_path / "d").exists() and not _locked(tmp_path)  # released: the folder it made removed


def test_entries_and_run_files(tmp_path):
    for name in (".summary.json.part-x1", "notes.txt", ".hidden", "a.part-1", "b"):
        (tmp_path / name).write_text("")
    assert sorted(output.entries(tmp_path)) == [".hidden", "a.part-1", "b", "notes.txt"]
    for name in ("scenario.toml", "timeseries.csv", "timeseries.npz", "summary.json", "fig1.png",
                 ".timeseries.csv.part-abc.csv"):
        assert output.is_run_file(name), name
    for name in ("notes.txt", "summary.json.bak", "part-x", ".hidden", "png", "a.part-1"):
        assert not output.is_run_file(name), name


def test_run_folder_takes_the_next_free_name_and_says_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = config.load("paper-nominal", ["seed=7"])
    with output.run_folder(None, sc) as first:
        assert first.path == Path("runs/paper-nominal-seed7") and first.note is None
        (first.path / "summary.json").write_text("{}")
    with output.run_folder(None, sc) as second:  # not empty: the next name
        assert second.path == Path("runs/paper-nominal-seed7-2")
        assert second.note == ("runs/paper-nominal-seed7 exists; writing to runs/paper-nominal-seed7-2 instead "
                               "(pass force=True to overwrite)")
        with output.run_folder(None, sc) as third:  # -2 is held (and empty): -3
            assert third.path == Path("runs/paper-nominal-seed7-3")
        with pytest.raises(OutputError) as info:
            output.run_folder("runs/paper-nominal-seed7-2", sc, force=True)
        assert str(info.value) == ("out 'runs/paper-nominal-seed7-2' is being written by another run; force "
                                   "cannot take it over")
    Path("empty").mkdir()
    (Path("empty") / ".timeseries.csv.part-1.csv").write_text("")  # an interrupted write's leftover
    with output.run_folder("empty", sc) as held:
        assert held.path == Path("empty") and held.note is None and os.listdir("empty") == []


def test_force_clears_a_run_folder_summary_first_and_refuses_a_foreign_one(tmp_path, monkeypatch):
    folder = tmp_path / "run"
    folder.mkdir()
    names = ("fig1.png", "scenario.toml", "summary.json", "timeseries.csv", "timeseries.npz")
    for name in names:
        (folder / name).write_text("x")
    gone = []
    unlink = Path.unlink
    monkeypatch.setattr(Path, "unlink", lambda self, *a: (gone.append(self.name), unlink(self, *a)))
    sc = config.load("paper-nominal")
    with output.run_folder(folder, sc, force=True) as held:
        assert held.path == folder and held.note is None and os.listdir(folder) == []
    assert gone[0] == "summary.json" and sorted(gone) == sorted(names)
    for foreign in ("notes.txt", "timeseries.csv"):  # a file a run does not write; a run's name, not a file
        (folder / "summary.json").write_text("x")
        (folder / foreign).mkdir() if foreign == "timeseries.csv" else (folder / foreign).write_text("x")
        with pytest.raises(OutputError) as info:
            output.run_folder(folder, sc, force=True)
        assert str(info.value) == (f"out {str(folder)!r} holds {foreign!r}, which is not a run's file; force only "
                                   "overwrites a run folder")
        assert (folder / "summary.json").exists() and not _locked(folder)  # nothing deleted, released
        shutil.rmtree(folder / foreign) if foreign == "timeseries.csv" else (folder / foreign).unlink()


def test_check_space_refuses_less_than_needed(tmp_path, monkeypatch):
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage._replace(free=5 * 2**20))
    output.check_space("out", tmp_path, 5 * 2**20)  # exactly enough
    with pytest.raises(OutputError) as info:
        output.check_space("out", tmp_path, 7.4 * 2**20)
    assert str(info.value) == f"out {str(tmp_path)!r} has 5 MB free; the results need about 7 MB"


def test_a_failed_write_names_the_file_and_the_reason_when_the_error_has_no_strerror(tmp_path):
    def fails(path):
        raise OSError("the writer gave up")

    with pytest.raises(OutputError) as info:
        output.atomic_write(tmp_path / "f.txt", fails)
    assert str(info.value) == f"cannot write {str(tmp_path / 'f.txt')!r}: the writer gave up"


STATUS_NAMES = [s.value for s in QPStatus]  # code = index


def _result(**changes):
    """A hand-made run of paper-nominal: 80 control steps (8 guidance steps), every 2nd control step logged;
    random logs with NaN bounds, status codes, and numbers that need an exponent."""
    rng = np.random.default_rng(5)
    control = {c: rng.normal(size=40) for c in ("z", "x", "y", "phi", "dpsi", "c_x", "c_y")}
    control["in_view"] = rng.integers(0, 2, size=40)
    guidance = {c: rng.normal(size=8) * 10.0 ** rng.integers(-7, 7, size=8)
                for c in ("t", "gamma", "lambda", "e_x", "z_hat", "z_0", "slack")}
    guidance["u_min_x"] = [np.nan, -1.0, np.nan, -2.5, np.nan, np.nan, -1e-5, 3e12]
    for col in ("qp_status", "qp_status_x", "qp_status_y"):
        guidance[col] = rng.integers(0, len(QPStatus), size=8)
    log = _known_log(control, guidance, n_c=40, n_g=8)
    exo = _Exo()
    exo.n_c = 80
    fields = dict(scenario=config.load("paper-nominal"), exo=exo, vehicles={"proposed": log}, steps=80,
                  sim_wall_s=0.5, log_stride=2)
    return SimResult(**{**fields, **changes})


def test_the_csv_is_the_same_whatever_its_block_and_each_field_is_its_number(tmp_path):
    result = _result()
    output.write_csv(result, tmp_path / "whole.csv")
    whole = (tmp_path / "whole.csv").read_text(encoding="utf-8")
    for block in (1, 3, 7):
        output.write_csv(result, tmp_path / f"b{block}.csv", block=block)
        assert (tmp_path / f"b{block}.csv").read_text(encoding="utf-8") == whole, block
    cols, table = output.guidance_table(result)  # every guidance step by default
    assert table.shape[0] == 8 and list(table[:, 0]) == list(np.arange(0, 80, 10) * 0.01)
    lines = whole.splitlines()
    assert lines[0].split(",") == cols and len(lines) == 9
    status = {c for c in cols if c.rpartition(".")[2] in ("qp_status", "qp_status_x", "qp_status_y")}
    assert len(status) == 3
    seen = set()
    for line, row in zip(lines[1:], table, strict=True):
        for col, field, value in zip(cols, line.split(","), row, strict=True):
            if col in status:
                assert field == STATUS_NAMES[int(value)]
            elif math.isnan(value):
                assert field == ""
            else:
                assert field == f"{value:.10g}" and float(field) == float(f"{value:.10g}")
            seen.add("e" if "e" in field else "nan" if field == "" else "status" if col in status else "plain")
    assert seen == {"e", "nan", "status", "plain"}  # each kind of field was met


def test_write_run_summary_npz_notes_and_a_streamed_guidance_log(tmp_path):
    streamed = tmp_path / "guidance.proposed.npy"
    plain = _result()
    np.save(streamed, plain.vehicles["proposed"].guidance)
    log = VehicleLog(plain.vehicles["proposed"].control, np.load(streamed, mmap_mode="r"), {"guidance": streamed})
    result = _result(vehicles={"proposed": log}, streamed={"guidance.proposed": streamed}, notes=["a note"],
                     interrupted=True)
    summary = output.write_run(result, tmp_path / "run", plots=False)
    text = (tmp_path / "run" / "summary.json").read_text(encoding="utf-8")
    assert text.splitlines()[:2] == ["{", '  "scenario": "paper-nominal",']  # indented by 2
    assert json.loads(text) == summary
    assert summary["notes"] == ["a note"] and summary["interrupted"] is True  # the run's own, kept
    assert summary["files"] == ["scenario.toml", "timeseries.csv", "timeseries.npz", "guidance.proposed.npy"]
    with np.load(tmp_path / "run" / "timeseries.npz") as z:
        assert list(z["qp_status_names"]) == STATUS_NAMES
        assert "proposed.control" in z.files and "proposed.guidance" not in z.files  # in its own file
    output.write_run(plain, tmp_path / "plain", plots=False)
    with np.load(tmp_path / "plain" / "timeseries.npz") as z:
        np.testing.assert_array_equal(z["proposed.guidance"], plain.vehicles["proposed"].guidance)


def test_a_summary_is_strict_json_a_nan_is_never_written(tmp_path):
    with pytest.raises(ValueError, match="JSON compliant"):
        output.write_run(_result(sim_wall_s=math.nan), tmp_path, plots=False)  # a NaN wall time (hand-made)
    assert not (tmp_path / "summary.json").exists()


def test_a_failed_write_still_writes_the_summary_and_says_what_was_kept(tmp_path, monkeypatch):
    def full(result, path, block=None):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(output, "write_csv", full)
    folder = tmp_path / "run"
    with pytest.raises(OutputError) as info:
        output.write_run(_result(notes=["a note"]), folder, plots=False)
    failure = f"cannot write {str(folder / 'timeseries.csv')!r}: No space left on device"
    assert str(info.value) == f"{failure}; kept in {str(folder)!r}: scenario.toml, summary.json"
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert summary["notes"] == ["a note", f"{failure}; files lists what was written"]
    assert summary["files"] == ["scenario.toml"] and summary["interrupted"] is False


def test_a_failed_summary_is_the_error_and_a_first_failure_comes_first(tmp_path, monkeypatch):
    write = output.atomic_write
    failing = set()

    def atomic_write(path, fn):
        if path.name in failing:
            raise OutputError(f"{path.name} failed")
        write(path, fn)

    monkeypatch.setattr(output, "atomic_write", atomic_write)
    failing.add("summary.json")
    with pytest.raises(OutputError) as info:
        output.write_run(_result(), tmp_path / "a", plots=False)
    assert str(info.value) == (f"summary.json failed; kept in {str(tmp_path / 'a')!r}: scenario.toml, "
                               "timeseries.csv, timeseries.npz")
    failing.add("scenario.toml")
    with pytest.raises(OutputError) as info:
        output.write_run(_result(), tmp_path / "b", plots=False)
    assert str(info.value) == f"scenario.toml failed; kept in {str(tmp_path / 'b')!r}: nothing"


def test_ctrl_c_while_writing_writes_the_summary_then_stops_and_other_errors_pass_through(tmp_path, monkeypatch):
    def interrupted(result, path, block=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "write_csv", interrupted)
    with pytest.raises(KeyboardInterrupt):
        output.write_run(_result(notes=["a note"]), tmp_path / "a", plots=False)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text(encoding="utf-8"))
    assert summary["interrupted"] is True and summary["files"] == ["scenario.toml"]
    assert summary["notes"] == ["a note", "interrupted while writing the results; files lists what was written"]

    def broken(result, path, block=None):
        raise ValueError("a bug in a writer")

    monkeypatch.setattr(output, "write_csv", broken)
    with pytest.raises(ValueError, match=r"^a bug in a writer$"):
        output.write_run(_result(), tmp_path / "b", plots=False)
    assert sorted(os.listdir(tmp_path / "b")) == ["scenario.toml"]  # no summary of a bug


def test_text_files_are_utf8_whatever_the_locale(tmp_path):
    import locale

    before = locale.setlocale(locale.LC_CTYPE)
    locale.setlocale(locale.LC_CTYPE, "C")  # an ASCII locale: open()'s default encoding is ASCII
    try:
        assert locale.getpreferredencoding(False).lower() in ("ansi_x3.4-1968", "ascii", "us-ascii")
        output.write_text(tmp_path / "t.txt", "z\u2080 \u2265 L_C, caf\u00e9")
        result = _result(scenario=config.load("paper-nominal", ["description=caf\u00e9 \u2014 Lemma 1"]))
        output.write_run(result, tmp_path / "run", plots=False)
    finally:
        locale.setlocale(locale.LC_CTYPE, before)
    assert (tmp_path / "t.txt").read_bytes() == "z\u2080 \u2265 L_C, caf\u00e9".encode()
    assert "caf\u00e9 \u2014 Lemma 1".encode() in (tmp_path / "run" / "scenario.toml").read_bytes()


def test_hold_and_run_folder_name_the_parameter_in_their_errors(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("x")
    (tmp_path / "to-file").symlink_to(tmp_path / "file")
    for path in (tmp_path / "file", tmp_path / "to-file"):  # a link to a file is not a folder either
        with pytest.raises(OutputError) as info:
            output.hold("out", path)
        assert str(info.value) == f"out {str(path)!r} exists and is not a folder"
    sc = config.load("paper-nominal")
    with pytest.raises(OutputError) as info:
        output.run_folder(tmp_path / "file", sc)
    assert str(info.value) == f"out {str(tmp_path / 'file')!r} exists and is not a folder"
    with pytest.raises(ParameterError) as info:
        output.run_folder("", sc)
    assert str(info.value) == "out ('') must name a folder of its own, e.g. runs/x (not '', '.', '..' or '/')"


def test_hold_opens_only_a_folder_and_probes_that_folder(tmp_path, monkeypatch):
    # a folder replaced by a file between its check and its open (another process): refused at the open
    (tmp_path / "now-a-file").write_text("x")
    monkeypatch.setattr(output, "make_folder", lambda param, path: False)
    with pytest.raises(OutputError) as info:
        output.hold("out", tmp_path / "now-a-file")
    assert str(info.value) == f"out {str(tmp_path / 'now-a-file')!r} cannot be opened: Not a directory"
    monkeypatch.undo()
    # the writability probe is made in the folder itself (here the only place that refuses it)
    real = tempfile.TemporaryFile

    def refuses_there(*args, dir=None, **kwargs):
        if dir is not None and Path(dir) == tmp_path / "ro":
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "TemporaryFile", refuses_there)
    with pytest.raises(OutputError) as info:
        output.hold("out", tmp_path / "ro")
    assert str(info.value) == f"out {str(tmp_path / 'ro')!r} is not writable: Read-only file system"
    with output.hold("out", tmp_path / "rw") as held:
        assert held is not None


def test_check_space_reads_the_folders_own_file_system(tmp_path):
    output.check_space("out", tmp_path, 1.0)  # one byte: there is room
    with pytest.raises(OutputError, match=r" MB free; the results need about "):
        output.check_space("out", tmp_path, float(shutil.disk_usage(tmp_path).free) * 4 + 2**40)


def test_output_file_names_the_parameter_when_its_folder_is_in_the_way(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError) as info:
        output.output_file("plot", tmp_path / "file" / "f.png", ".png")
    assert str(info.value) == f"plot {str(tmp_path / 'file')!r} exists and is not a folder"


def test_run_folder_clears_a_leftover_of_its_own_folder_whatever_the_working_folder(tmp_path, monkeypatch):
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")  # an empty working folder
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / ".summary.json.part-1.json").write_text("")  # an interrupted write's leftover
    with output.run_folder(tmp_path / "run", config.load("paper-nominal")) as held:
        assert held.path == tmp_path / "run" and os.listdir(tmp_path / "run") == []


# --- config -----------------------------------------------------------------------------------------------


def _nmpc_error(flies=True, **changes):
    """The ConfigError of NMPC.validate at a 10 Hz guidance period (horizon '2s' = 20 steps), or None."""
    try:
        dataclasses.replace(NMPC(), **changes).validate("nmpc", 0.1, flies)
    except ConfigError as exc:
        return str(exc)
    return None


def test_every_nmpc_rule_with_its_message_and_its_boundary():
    accepted = (dict(horizon=100), dict(horizon=101, flies=False), dict(plan_max_age=19), dict(max_iter=1),
                dict(Q=(0.5, 0.0, 30.0)), dict(Q_z=(0.5, 0.0, 0.0)), dict(height_m=0.5), dict(margin_m=0.0),
                dict(fallback=()), dict(fallback=("ipopt", "sqp-rti:piqp")), dict(safe_input="hover"))
    for changes in accepted:
        assert _nmpc_error(**changes) is None, changes
    refused = {
        "nmpc.horizon ('abc') must be an integer number of steps or seconds like '3s'": dict(horizon="abc"),
        "nmpc.plan_max_age ('x') must be an integer number of steps or seconds like '3s'": dict(plan_max_age="x"),
        ("nmpc.horizon (101, 101 steps) must be at most 100 steps of 1/rates.guidance_hz: the OCP's build grows "
         "as P^2.5 (3 s and 140 MB at 100 steps, 18 s at 200), and at 100 one real-time step takes about a 10 Hz "
         "period (docs/nmpc.md)"): dict(horizon=101),
        ("nmpc.plan_max_age (20, 20 steps) must be shorter than nmpc.horizon ('2s', 20 steps): the plan has no "
         "input beyond it"): dict(plan_max_age=20),
        "nmpc.safe_input ('hovr') must be one of 'linear-mpc', 'hover' (did you mean 'hover'?)":
            dict(safe_input="hovr"),
        "nmpc.fallback (['ipopt', 'ipopt']) must not repeat a name or nmpc.solver ('sqp-rti:qpoases')":
            dict(fallback=("ipopt", "ipopt")),
        "nmpc.fallback (['sqp-rti:qpoases']) must not repeat a name or nmpc.solver ('sqp-rti:qpoases')":
            dict(fallback=("sqp-rti:qpoases",)),
        "nmpc.Q[1] (-1.0) must be >= 0": dict(Q=(30.0, -1.0, 30.0)),
        "nmpc.Q_z[2] (-1.0) must be >= 0": dict(Q_z=(30.0, 10.0, -1.0)),
        ("nmpc.Q[0] (0.0) and nmpc.Q_z[0] (30.0) must be > 0 (the footprint centre and the altitude are "
         "tracked)"): dict(Q=(0.0, 10.0, 30.0)),
        ("nmpc.Q[0] (30.0) and nmpc.Q_z[0] (0.0) must be > 0 (the footprint centre and the altitude are "
         "tracked)"): dict(Q_z=(0.0, 10.0, 0.0)),
        "nmpc.R (0.0) must be > 0 (eq. 49)": dict(R=0.0),
        'nmpc.height_m (0.0) must be > 0 (m) or "z0"': dict(height_m=0.0),
        "nmpc.height_m ('z1') must be > 0 (m) or \"z0\"": dict(height_m="z1"),
        "nmpc.margin_m (-0.5) must be >= 0": dict(margin_m=-0.5),
        "nmpc.slack_penalty (0.0) must be > 0": dict(slack_penalty=0.0),
        "nmpc.max_iter (0) must be >= 1": dict(max_iter=0),
        "nmpc.tolerance (0.0) must be > 0": dict(tolerance=0.0),
        "nmpc.deadline_fraction (0.0) must be > 0": dict(deadline_fraction=0.0),
    }
    for message, changes in refused.items():
        assert _nmpc_error(**changes) == message, changes


def test_scenario_rules_at_their_boundaries_and_the_name_message():
    period = (1.0 / 10.0) * (1 - 1e-9)  # one 10 Hz guidance period, less the rule's relative 1e-9
    assert config.load("paper-nominal", duration_s=period).duration_s == period
    refused = {
        ("name ('bad name!') must be a plain name of up to 100 letters, digits, '_', '.', '+', '-', starting "
         "with a letter or digit (it names the run folder)"): dict(name="bad name!"),
        "duration_s (1.0) must be at least one guidance period, 1/rates.guidance_hz (2 s)":
            dict(duration_s=1.0, overrides=["rates.guidance_hz=0.5"]),  # 0.5 Hz: a 2 s period
        "rates.guidance_hz (0.0) must be > 0": dict(duration_s=0.5, overrides=["rates.guidance_hz=0.0"]),
        "seed (1.5) must be int": dict(scenario=dataclasses.replace(config.load("paper-nominal"), seed=1.5)),
        "target.accel_scale (-1.0) must be >= 0": dict(overrides=["target.accel_scale=-1"]),
        "disturbance.translational_scale (-1.0) must be >= 0": dict(overrides=["disturbance.translational_scale=-1"]),
    }
    for message, how in refused.items():
        with pytest.raises(ConfigError) as info:
            if "scenario" in how:
                how["scenario"].validate()  # built in Python: its types checked as a file's are
            else:
                config.load("paper-nominal", how.pop("overrides", []), **how)
        assert str(info.value) == message


def test_a_free_form_table_takes_any_key():
    sc = config.load("paper-nominal", ["nmpc.settings.print_level=0", "nmpc.settings.linear_solver=mumps"])
    assert sc.nmpc.settings == {"print_level": 0, "linear_solver": "mumps"}


def test_bundled_descriptions_are_their_files_first_lines_whatever_the_locale():
    import locale
    import tomllib
    from importlib import resources

    expected = {}
    for entry in resources.files("gmt_mpc.scenarios").iterdir():
        if entry.name.endswith(".toml"):
            text = entry.read_bytes().decode("utf-8")
            expected[entry.name[:-5]] = tomllib.loads(text)["description"].strip().splitlines()[0]
    assert any(not d.isascii() for d in expected.values())  # one holds non-ASCII text (a UTF-8 file)
    before = locale.setlocale(locale.LC_CTYPE)
    locale.setlocale(locale.LC_CTYPE, "C")
    try:
        names = config.bundled()
    finally:
        locale.setlocale(locale.LC_CTYPE, before)
    assert names == expected and list(names) == sorted(expected)


def _fifo_guard(seconds=10.0):
    """Fail instead of hanging: an open() that waits for a FIFO's writer is interrupted."""
    import signal

    def timeout(signum, frame):
        raise TimeoutError("open() waited for a writer")

    old = signal.signal(signal.SIGALRM, timeout)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    return lambda: (signal.setitimer(signal.ITIMER_REAL, 0), signal.signal(signal.SIGALRM, old))


def test_a_scenario_file_must_be_a_regular_file_of_bounded_size(tmp_path, monkeypatch):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    done = _fifo_guard()
    try:
        with pytest.raises(ConfigError) as info:
            config.load(fifo)
    finally:
        done()
    assert str(info.value) == f"cannot read scenario file {str(fifo)!r}: not a regular file"
    limit = sources.MAX_FILE_BYTES
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(limit + 1)
    with pytest.raises(ConfigError) as info:
        config.load(big)
    assert str(info.value) == (f"cannot read scenario file {str(big)!r}: {limit + 1} bytes, more than the {limit} "
                               "a scenario file may have")
    # exactly the limit is read whole: its last byte matters
    head = b"#"
    tail = b"\nseed = 7"
    exact = tmp_path / "exact.toml"
    exact.write_bytes(head + b"x" * (limit - len(head) - len(tail)) + tail)
    assert exact.stat().st_size == limit
    assert sources.read(exact) == {"seed": 7}


def test_a_scenario_file_that_grows_after_its_size_check_is_read_up_to_the_limit_and_one_byte(tmp_path,
                                                                                                monkeypatch):
    limit = sources.MAX_FILE_BYTES
    line = b"seed = 1\n"
    grown = tmp_path / "grown.toml"
    # bytes 0 .. limit: a seed, then a comment whose newline is byte limit (the last one read)
    grown.write_bytes(line + b"#" + b"x" * (limit - len(line) - 1) + b"\nduration_s = 5.0\n")
    real = os.fstat

    def small(fd):  # as if the file had been 100 bytes when it was checked
        st = real(fd)
        return os.stat_result((*tuple(st)[:6], 100, *tuple(st)[7:10]))

    monkeypatch.setattr(os, "fstat", small)
    assert sources.read(grown) == {"seed": 1}


def test_a_missing_scenario_file_says_why(tmp_path):
    with pytest.raises(ConfigError) as info:
        config.load(tmp_path / "none.toml")
    assert str(info.value) == f"cannot read scenario file {str(tmp_path / 'none.toml')!r}: No such file or directory"


def _config_error(*args, **kwargs):
    with pytest.raises(ConfigError) as info:
        config.load(*args, **kwargs)
    return str(info.value)


def test_override_values_are_one_line_and_not_nested_too_deeply():
    assert _config_error("paper-nominal", ["description=a\nb"]) == (
        "overrides description: the value 'a\\nb' holds a newline or control character; a value is one line")
    assert config.load("paper-nominal", ["description=a\tb"]).description == "a\tb"  # a tab is one line
    deep = "[" * 5000 + "]" * 5000
    assert _config_error("paper-nominal", [f"initial.xi={deep}"]) == (
        "overrides initial.xi: the value is nested too deeply")


def test_a_scenario_file_nested_too_deeply(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("description = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    assert _config_error(path) == f"invalid TOML in {path}: nested too deeply"


def test_the_nmpc_rules_through_a_scenario():
    assert _config_error("paper-nominal", ["nmpc.R=0"]) == "nmpc.R (0.0) must be > 0 (eq. 49)"
    flies = ["vehicles=['proposed', 'nmpc-fov']", "nmpc.horizon=101"]
    assert _config_error("paper-nominal", flies).startswith("nmpc.horizon (101, 101 steps) must be at most 100")
    assert config.load("paper-nominal", ["nmpc.horizon=101"]).nmpc.horizon == 101  # no nmpc-fov: not built


def test_load_takes_one_override_or_a_list_of_strings():
    assert config.load("paper-nominal", "seed=3").seed == 3
    for bad in (5, ["seed=3", 4]):
        with pytest.raises(ParameterTypeError) as info:
            config.load("paper-nominal", bad)
        assert str(info.value) == f"overrides ({bad!r}) must be a list of 'KEY=VALUE' strings"
    with pytest.raises(ParameterTypeError) as info:
        sources.read(5)
    assert str(info.value) == "source (5) must be a bundled scenario name or a path to a TOML file"


def test_a_file_named_like_a_bundled_scenario_is_not_read_and_the_warning_names_the_caller(tmp_path,
                                                                                            monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("paper-nominal").write_text("seed = 9\n", encoding="utf-8")
    seen = []

    def spy(message, category=None, stacklevel=1, **kwargs):
        read_frame = sys._getframe(1)  # the frame that warned: read's
        category = UserWarning if category is None else category  # warnings.warn's default
        seen.append((str(message), category, sys._getframe(stacklevel) is read_frame.f_back))

    monkeypatch.setattr(warnings, "warn", spy)
    assert sources.read("paper-nominal") != {"seed": 9}  # the bundled one
    assert seen[0] == ("'paper-nominal' is the bundled scenario, not the file 'paper-nominal' here (write "
                       "./paper-nominal for that one)", UserWarning, True)
    assert config.load("paper-nominal").seed == 0 and config.load("./paper-nominal").seed == 9


def test_a_bundled_scenario_with_non_ascii_text_loads_whatever_the_locale():
    import locale

    before = locale.setlocale(locale.LC_CTYPE)
    locale.setlocale(locale.LC_CTYPE, "C")
    try:
        sc = config.load("paper-accel-error")
    finally:
        locale.setlocale(locale.LC_CTYPE, before)
    assert not sc.description.isascii()


def test_an_unknown_key_is_shown_on_one_line_as_written(tmp_path):
    path = tmp_path / "keys.toml"
    path.write_text('"a\\nb" = 1\n', encoding="utf-8")  # a key holding a newline
    assert _config_error(path) == "unknown key a\\nb"
    path.write_text('"a\\\\b" = 1\n', encoding="utf-8")  # a key holding a backslash: printable, as it is
    assert _config_error(path) == "unknown key a\\b"


def test_union_fields_keep_an_integer_convert_to_float_and_refuse_none_and_infinities():
    sc = config.load("paper-nominal", ["nmpc.settings.max_iter=1", "nmpc.height_m=2"])
    assert sc.nmpc.settings == {"max_iter": 1} and type(sc.nmpc.settings["max_iter"]) is int
    assert sc.nmpc.height_m == 2.0 and type(sc.nmpc.height_m) is float  # float | str: the number as a float
    assert _config_error("paper-nominal", ["nmpc.height_m=inf"]) == "nmpc.height_m (inf) must be finite"
    assert _config_error("paper-nominal", ["rates.control_hz=inf"]) == "rates.control_hz (inf) must be finite"
    built = config.load("paper-nominal")
    with pytest.raises(ConfigError) as info:
        dataclasses.replace(built, nmpc=dataclasses.replace(built.nmpc, horizon=None)).validate()
    assert str(info.value) == "nmpc.horizon (None) must be int or str"


def test_defaults_of_load_set_key_and_nmpc_validate():
    assert config.load().name == "paper-nominal"  # the default scenario
    assert _config_error(sed=1) == "unknown key sed (did you mean seed?)"  # no 'overrides: ' context here
    assert _config_error("paper-nominal", ["sed=1"]) == "overrides: unknown key sed (did you mean seed?)"
    with pytest.raises(ConfigError, match=r"^nmpc\.horizon \(101, 101 steps\) must be at most 100 steps"):
        dataclasses.replace(NMPC(), horizon=101).validate("nmpc", 0.1)  # flies by default


# --- mpc --------------------------------------------------------------------------------------------------


def _mpc():
    return LinearMPC(ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)


def test_a_bound_given_after_calls_without_it_is_applied():
    """The hot path keeps one entry per type of each bound: an entry made for calls without a bound must not
    answer a call with it (each case's bound is active: its answer differs from the unbounded one)."""
    e = np.array([2.0, -1.0, 0.0])
    for bound, state in (({"lower": 1.5}, e), ({"upper": -1.5}, -e), ({"u_min": -1.0}, e), ({"u_max": 1.0}, -e)):
        m = _mpc()
        free = m.solve_constrained(state).u
        m.solve_constrained(state)  # the entry without bounds, used once
        got = m.solve_constrained(state, **bound).u
        want = _mpc().solve_constrained(state, **bound).u  # a fresh controller: the general path
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=str(bound))
        assert np.max(np.abs(want - free)) > 0.1, bound


def test_the_hot_path_answers_a_sequence_as_fresh_controllers_do():
    """Close states in a row (the previous set holds: a hit) and jumps (a miss), bounds that bind or not: the
    same input, status and slack as a controller that has seen no call before."""
    rng = np.random.default_rng(3)
    bounds = {"lower": 1.0, "u_min": -3.0}
    m = _mpc()
    e = np.array([2.0, -1.0, 0.0])
    for k in range(40):
        e = e + rng.normal(scale=0.02, size=3) if k % 7 else rng.normal(scale=2.0, size=3)
        got, want = m.solve_constrained(e, **bounds), _mpc().solve_constrained(e.tolist(), **bounds)
        # the same optimum (unique: H is positive definite), from a region's map or a walk: equal to rounding;
        # not the active set, which at a degenerate optimum depends on the path (a fresh walk may leave out a
        # row with a zero multiplier that a kept region holds)
        np.testing.assert_allclose(got.u, want.u, rtol=1e-12, atol=1e-12, err_msg=str(k))
        assert (got.status, got.slack) == (want.status, want.slack), k


def test_after_a_hot_call_other_states_and_bounds_are_answered_or_refused_as_on_the_general_path():
    bounds = {"lower": 1.5, "u_min": -3.0}
    e = np.array([2.0, -1.0, 0.0])
    m = _mpc()
    m.solve_constrained(e, **bounds)
    m.solve_constrained(e, **bounds)  # the entry has the bounds' values now
    # the same types of bounds with other values: the new values apply
    np.testing.assert_array_equal(m.solve_constrained(e, lower=1.0, u_min=-3.0).u,
                                  _mpc().solve_constrained(e, lower=1.0, u_min=-3.0).u)
    m.solve_constrained(e, **bounds)
    # an integer state (the compiled test has no signature for it): its float64 copy's answer
    np.testing.assert_array_equal(m.solve_constrained(np.array([2, -1, 0]), **bounds).u,
                                  _mpc().solve_constrained(e, **bounds).u)
    for bad, message in ((np.array([1.0, 2.0]), r"^e has length 2, must have length 3$"),
                         (np.array([1.0, 2.0, 3.0, 4.0]), r"^e has length 4, must have length 3$"),
                         (np.array([np.nan, 0.0, 0.0]), r"^e \(\[nan, 0\.0, 0\.0\]\) must be finite$")):
        m.solve_constrained(e, **bounds)
        with pytest.raises(ParameterError, match=message):
            m.solve_constrained(bad, **bounds)


def test_a_constrained_loop_answers_with_the_exact_solver_by_default():
    from gmt_mpc.mpc import ConstrainedMPC
    from gmt_mpc.qp import ExactSolver

    m = _mpc()
    layout, values = m.bounds(lower=1.5)
    loop = ConstrainedMPC(m, layout)  # no solver named
    assert isinstance(loop.backend, ExactSolver) and loop.backend is loop.exact
    np.testing.assert_array_equal(loop.policy.answer(np.concatenate(([2.0, -1.0, 0.0], values))).u,
                                  m.solve_constrained([2.0, -1.0, 0.0], lower=1.5).u)


def test_an_integer_bound_too_large_for_a_float_is_refused_as_not_finite():
    with pytest.raises(ParameterError, match=r"^lower \(1000+\) must be finite$"):
        _mpc().solve_constrained(np.array([2.0, -1.0, 0.0]), lower=10**400)
