"""Every QP backend on recorded and random fallback QPs (eq. 50): the same as ``gmt-mpc bench qp``.

    python benchmarks/qp_backends.py [--quick] [--solvers exact,daqp,...] [--json out/bench.json]
"""

from __future__ import annotations

import sys

from gmt_mpc.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "qp", *sys.argv[1:]]))
