"""The JSON Schema of ``summary.json`` (shipped as ``gmt_mpc/summary.schema.json``) and its Markdown rendering.

Every field has a ``unit`` and a ``description``; ``gmt-mpc schema`` prints the schema, and
``docs/outputs.md`` is :func:`markdown` (a test keeps the two, and real summaries, in step).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import cache
from importlib import resources
from typing import Any

HEADER = """# Outputs of a run

`gmt-mpc run` writes a folder (default `runs/<scenario>-seed<seed>`) with:

- `scenario.toml`: the scenario fully resolved (`gmt-mpc show` prints the same);
- `timeseries.csv`: the guidance-rate log (10 Hz), one column per quantity, named `<vehicle>.<name>`; the
  states use the model's names (`z, dz, x, dx, y, dy, phi, dphi, theta, dtheta, psi, dpsi`), the QP outcomes
  (`qp_status`, `qp_status_x`, `qp_status_y`) are the status strings below;
- `timeseries.npz`: everything at the control rate (100 Hz) and the guidance rate: `<vehicle>.control` with
  its columns named in `control_rows`, `<vehicle>.guidance` with its columns in `guidance_columns`, the
  same names as the CSV; the QP outcomes there are integer codes, named in `qp_status_names` (code = index);
  with `--log-rate` the control log at that rate;
- with `--stream`: `control.<vehicle>.npy` and `guidance.<vehicle>.npy`, the full-rate logs written as the run
  goes (`timeseries.npz` then holds no `<vehicle>.guidance`: it is `guidance.<vehicle>.npy`);
- `fig*.png`: the figures (`gmt_mpc.plots`);
- `summary.json`, last (a folder with a summary is complete). Its fields follow; `gmt-mpc schema` prints the
  JSON Schema they are checked against (`gmt_mpc/summary.schema.json`).

*Measured* errors are what the guidance sees (eq. 9 with the sensor errors of eq. 10); *true* errors use the
simulated vehicle and target positions. QP outcomes are the strings of `gmt_mpc.qp.QPStatus`.

This file is generated: `python -c "import gmt_mpc.schema as s; print(s.markdown(), end='')" > docs/outputs.md`.

| field | type | unit | meaning |
|---|---|---|---|
"""


@cache
def summary_schema() -> dict[str, Any]:
    """The JSON Schema of ``summary.json``."""
    text = resources.files("gmt_mpc").joinpath("summary.schema.json").read_text(encoding="utf-8")
    return json.loads(text)


def fields(node: dict[str, Any] | None = None, prefix: str = "") -> Iterator[tuple[str, dict[str, Any]]]:
    """Every field of the schema, depth first, as (dotted path, its schema); vehicles once, as ``<vehicle>``."""
    node = summary_schema() if node is None else node
    props = node.get("properties", {})
    if prefix == "vehicles." or prefix.endswith("vehicles."):
        first = next(iter(props.values()))
        yield f"{prefix}<vehicle>", first
        yield from fields(first, f"{prefix}<vehicle>.")
        return
    for name, sub in props.items():
        path = f"{prefix}{name}"
        yield path, sub
        if "properties" in sub:
            yield from fields(sub, f"{path}.")


def markdown() -> str:
    """``docs/outputs.md``: the run folder's files and a table of every summary field."""
    rows = []
    for path, sub in fields():
        kind = sub.get("type", "")
        kind = " or ".join(kind) if isinstance(kind, list) else kind
        rows.append(f"| `{path}` | {kind} | {sub.get('unit', '-')} | {sub.get('description', '')} |")
    return HEADER + "\n".join(rows) + "\n"


def dumps() -> str:
    """The schema as indented JSON (what ``gmt-mpc schema`` prints)."""
    return json.dumps(summary_schema(), indent=2, ensure_ascii=False) + "\n"
