"""Every QP backend on recorded and random fallback QPs (eq. 50): the same as ``gmt-mpc bench qp``.

    python benchmarks/qp_backends.py [--quick] [--solvers exact,daqp,...] [--json out/bench.json] [--export DIR]

Each backend's own call (``solver us``) beside the toolkit's call (``call us``), warm and cold, on one BLAS
thread; exact against DAQP's own call at four (P, N); ``--json`` adds the raw times, the ECDF and the
machine; ``--export`` the instances as a qpbenchmark test set (see ``gmt_mpc.bench``).
"""

from __future__ import annotations

import sys

from gmt_mpc.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "qp", *sys.argv[1:]]))
