"""The KEY=VALUE and grid parser (config/overrides.py): hand cases and a round trip property."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gmt_mpc.config.overrides import assignment, inline, parse_grid, parse_value
from gmt_mpc.errors import ConfigError


def test_grid_by_hand():
    assert parse_grid(["translational.Q=[1,2,3],[4, 5,6]", "terrain.kind=flat,hills", " seed = 1"]) == {
        "translational.Q": [[1, 2, 3], [4, 5, 6]], "terrain.kind": ["flat", "hills"], "seed": [1]}
    assert parse_grid(['target.segments=[{t = 1, a = [1, 2]}],[]']) == {
        "target.segments": [[{"t": 1, "a": [1, 2]}], []]}
    assert parse_grid([]) == {}
    assert parse_grid(["terrain.kind=XY,flat"]) == {"terrain.kind": ["XY", "flat"]}  # any letters split


@pytest.mark.parametrize(("specs", "message"), [
    (["seed"], r"^grid 'seed' must look like KEY=V1,V2,\.\.\. e\.g\. translational\.N=2,3$"),
    (["=1,2"], r"^grid '=1,2' must look like KEY=V1,V2"),
    (["seed= "], r"^grid 'seed= ' must look like KEY=V1,V2"),
    (["seed=1", "seed =2"], r"^grid seed is given twice$"),
    (["translational.N=2,[3"], r"^grid translational.N: cannot parse value '\[3' as TOML$"),
    (["seed=1,,2"], r"^grid seed: empty value$"),
])
def test_bad_grids_are_named(specs, message):
    with pytest.raises(ConfigError, match=message):
        parse_grid(specs)


def test_values_by_hand():
    assert parse_value("overrides", "k", " 2 ") == 2
    assert parse_value("overrides", "k", "1.5e3") == 1500.0
    assert parse_value("overrides", "k", "hills") == "hills"  # a bare word is a string
    assert parse_value("overrides", "k", '"a b"') == "a b"
    assert parse_value("overrides", "k", "true") is True
    for text in ("[1, 2", "{a = ", "'x", "a=b", "1,2"):
        with pytest.raises(ConfigError, match=r"^overrides k: cannot parse value .* as TOML$"):
            parse_value("overrides", "k", text)


scalars = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=False, allow_infinity=False), st.booleans(),
                    st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.from_regex(r"[a-z][a-z0-9_]{0,5}", fullmatch=True), inner,
                                                 max_size=3)), max_leaves=8)


@given(values)
def test_assignment_reads_back(value):
    """inline() writes one line of TOML (tables inline) that parse_value reads back as the same value."""
    text = inline(value)
    assert "\n" not in text
    key, _, rest = assignment("a.b", value).partition("=")
    assert key == "a.b" and rest == text
    assert parse_value("overrides", "a.b", text) == value
