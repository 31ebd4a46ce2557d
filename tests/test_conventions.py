"""Conventions (issue 14): the Lemma-1 warning (shown where it matters, pointing at the user's call, naming how
to silence it), the shipped scenarios' descriptions, and a sweep from a script without a __main__ guard."""

import subprocess
import sys
import textwrap
import warnings

import pytest

import gmt_mpc as g
from gmt_mpc import config
from gmt_mpc.errors import LemmaWarning


@pytest.mark.parametrize("name", list(config.bundled()))
def test_shipped_scenarios_say_why_they_break_lemma1_and_are_not_warned_about(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        sc = g.load_scenario(name)
    if sc.guidance.z0_mode == "offset" and sc.guidance.dz0_m < 3.0:
        assert "Lemma 1" in sc.description


def test_the_warning_points_at_the_users_call_and_names_how_to_silence_it():
    with pytest.warns(LemmaWarning) as record:
        g.load_scenario("paper-nominal", ['description="my own"'])
    (w,) = [r for r in record if issubclass(r.category, LemmaWarning)]
    assert w.filename == __file__
    text = str(w.message)
    assert "filterwarnings" in text and "LemmaWarning" in text and "z0_mode" in text and "description" in text


def test_a_sweep_in_a_script_without_main_guard_fails_in_one_line(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(textwrap.dedent("""
        import gmt_mpc
        gmt_mpc.sweep("paper-nominal", ["translational.N=2,3"], workers=2, overrides=["duration_s=1"],
                      progress=False)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("gmt_mpc.errors.GmtMpcError: sweep:") and '__name__ == "__main__"' in last
    assert "RuntimeError" not in out.stderr and "BrokenProcessPool" not in out.stderr
