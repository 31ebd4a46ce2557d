"""The README's Python example runs as written, and its set-up commands are the ones CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    r = namespace["r"]
    assert r.status == "optimal" and r.active == (1,) and r.dropped == (0,)
    s = namespace["s"]
    assert s.status == "softened" and list(s.u) == [9.0, 9.0] and abs(s.slack - 0.17) < 1e-12
    assert namespace["L_C"] == 3.0


def test_ci_runs_the_readme_test_command():
    assert "pip install '.[test]' && pytest" in README
    assert "pip install '.[test]' && pytest" in (ROOT / ".ci" / "run").read_text()
    assert "pip install . && gmt-mpc run" in README
