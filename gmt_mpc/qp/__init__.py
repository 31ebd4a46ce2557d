"""QP data, results and backends for the constrained altitude problem (eq. 50)."""

from .exact import ExactSolver, solve_qp
from .problem import ParametricQP, QPData, QPResult
from .registry import available, make_backend, register

__all__ = ["ExactSolver", "ParametricQP", "QPData", "QPResult", "available", "make_backend", "register",
           "solve_qp"]
