"""The paper's toolchain (CasADi + IPOPT, :mod:`dfmpc.ocp.casadi_ocp`) against the cvxpy reference.

Each CasADi solve takes several seconds (about 15 s on 2 cores), so every state is solved once
per module and shared by the tests.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

try:
    import casadi
except ImportError:
    # CI installs the bench extra: there a missing (or broken) casadi is an error, not a skip
    if os.environ.get("CI"):
        raise
    pytest.skip("casadi is an optional bench extra: pip install -e '.[bench]'", allow_module_level=True)

from dfmpc.controllers.dfmpc import DFMPC  # noqa: E402  (after the import check)
from dfmpc.core.worstcase import exact_row_maxima  # noqa: E402
from dfmpc.ocp.casadi_ocp import CasadiOCP  # noqa: E402
from dfmpc.ocp.dualized import DualizedOCP  # noqa: E402

REL_TOL = 1e-6
FEAS_TOL = 1e-5


@pytest.fixture(scope="module")
def casadi_ocp(paper):
    return CasadiOCP(paper)


@pytest.fixture(scope="module")
def reference(paper):
    return DualizedOCP(paper)


@pytest.fixture(scope="module")
def states(paper):
    """``(x, o, k)`` at k = 0 and one closed-loop step later (zero human acceleration)."""
    u0 = DFMPC(paper).solve(paper.x0, paper.o0, 0).u0
    x1 = paper.A @ paper.x0 + paper.B @ u0
    o1 = paper.T @ paper.o0
    return [(np.asarray(paper.x0, float), np.asarray(paper.o0, float), 0), (x1, o1, 1)]


@pytest.fixture(scope="module")
def timed_solutions(casadi_ocp, states):
    """Each state's solve and the seconds of the call by a clock outside the solver."""
    out = []
    for x, o, k in states:
        t0 = time.perf_counter()
        res = casadi_ocp.solve(x, o, k)
        out.append((res, time.perf_counter() - t0))
    return out


@pytest.fixture(scope="module")
def solutions(timed_solutions):
    return [res for res, _ in timed_solutions]


def _check_agreement(out, ref):
    assert out["status"] == "optimal", out.get("return_status")
    assert ref["status"] == "optimal"
    assert out["objective"] == pytest.approx(ref["objective"], rel=REL_TOL)


def _check_robust(paper, ocp, out, x, o, k):
    st = ocp.structure
    A, b = st.rows_at(st.join(out["mu"], out["M"]), x, o)
    worst = exact_row_maxima(paper.admissible.build(k, o), A, b)
    assert np.max(worst) <= FEAS_TOL


def test_ipopt_solves_a_small_nlp_with_a_known_optimum():
    """Not slow, so the default tier fails when casadi imports but IPOPT does not load: the
    minimum of (x - 3)^2 + (y + 1)^2 subject to x + y >= 4 is at (4, 0) (by hand: the projection
    of (3, -1) onto the half-plane), with value 2."""
    x = casadi.SX.sym("x", 2)
    f = (x[0] - 3) ** 2 + (x[1] + 1) ** 2
    solver = casadi.nlpsol("s", "ipopt", {"x": x, "f": f, "g": x[0] + x[1]}, {"ipopt.print_level": 0, "print_time": 0})
    out = solver(x0=[0.0, 0.0], lbg=4.0, ubg=np.inf)
    assert solver.stats()["success"]
    assert np.allclose(np.asarray(out["x"]).ravel(), [4.0, 0.0], atol=1e-6)
    assert float(out["f"]) == pytest.approx(2.0, abs=1e-6)


@pytest.mark.slow  # about 15 s per IPOPT solve
def test_k0_objective_matches_reference(paper, reference, timed_solutions, states):
    x, o, k = states[0]
    out, wall = timed_solutions[0]
    _check_agreement(out, reference.solve(x, o, k))
    assert out["objective"] == pytest.approx(10968.914, rel=1e-6)
    # the reported time is a part of the call's, as measured around it
    assert out["iterations"] > 0 and 0 < out["solve_time"] <= wall


@pytest.mark.slow
def test_k0_policy_is_robustly_feasible(paper, casadi_ocp, solutions, states):
    _check_robust(paper, casadi_ocp, solutions[0], *states[0])


@pytest.mark.slow
def test_policy_shape_and_causality(casadi_ocp, solutions):
    st = casadi_ocp.structure
    for out in solutions:
        assert out["mu"].shape == (st.N * st.m,)
        assert out["M"].shape == st.mask.shape
        assert np.all(out["M"][~st.mask] == 0)  # strictly block lower triangular


@pytest.mark.slow
def test_second_state_matches_reference_and_is_robustly_feasible(paper, casadi_ocp, reference, solutions, states):
    x, o, k = states[1]
    out = solutions[1]
    _check_agreement(out, reference.solve(x, o, k))
    _check_robust(paper, casadi_ocp, out, x, o, k)
