"""QP data, results and backends for the constrained altitude problem (eq. 50)."""

from ..errors import BackendUnavailableError
from .exact import ExactSolver, solve_qp
from .problem import ParametricQP, QPData, QPResult, QPStatus, validate
from .registry import available, check, known, make_backend, register

__all__ = ["BackendUnavailableError", "ExactSolver", "ParametricQP", "QPData", "QPResult", "QPStatus", "available",
           "check",
           "known", "make_backend", "register", "solve_qp", "validate"]
