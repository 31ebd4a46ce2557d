"""OSQP's report of a Ctrl-C it took, read in one place for the ``osqp`` and ``qpsolvers:osqp`` backends."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

osqp = pytest.importorskip("osqp")

from gmt_mpc.qp import qpsolvers_backend  # noqa: E402
from gmt_mpc.qp.osqp_backend import interrupted  # noqa: E402


@pytest.mark.parametrize("status", list(osqp.SolverStatus))
def test_only_osqps_sigint_status_reads_as_interrupted(status: osqp.SolverStatus) -> None:
    info = SimpleNamespace(status_val=status, status="whatever the text says")
    assert interrupted(info) is (status == osqp.SolverStatus.OSQP_SIGINT)
    # qpsolvers keeps OSQP's info in its extras: the same reading
    assert qpsolvers_backend.INTERRUPTED["osqp"]({"info": info}) is interrupted(info)


def test_its_numeric_value_is_osqp_1s() -> None:
    """OSQP 1.x numbers the status 10 (0.6 had -5, which is SCS's SIGINT value): the enum, not a literal."""
    assert interrupted(SimpleNamespace(status_val=10))
    assert not interrupted(SimpleNamespace(status_val=-5))


@pytest.mark.parametrize("info", [None, SimpleNamespace(status="interrupted"), object()])
def test_no_info_or_no_status_value_is_not_an_interrupt(info: object) -> None:
    assert not interrupted(info)
    assert not qpsolvers_backend.INTERRUPTED["osqp"]({} if info is None else {"info": info})
