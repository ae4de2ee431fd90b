"""The exact OCP (eq. OCP) written the way the paper did it: CasADi ``Opti`` solved with IPOPT.

The paper's authors used Octave and the CasADi toolbox (section 4).  This module writes the same
fully dualized problem as :class:`~dfmpc.ocp.dualized.DualizedOCP` in CasADi's matrix syntax, so
the benchmark (``dfmpc bench --include casadi``) can compare the paper's toolchain with the
optimized solver.  ``casadi`` is an optional dependency (the ``bench`` extra,
``pip install -e '.[bench]'``); importing this module raises :class:`ImportError` without it.

Formulation (disturbance policy, eq. inputParam2): ``u = mu + M w`` with ``M`` strictly block
lower triangular; only the free entries of ``M`` (``OCPStructure.mask``) are decision variables.
Every robust row ``j`` of ``Pi_k`` is dualized against the whole admissible set
``W_k = {w : P w <= q}`` (the paper's Remark on implementation)::

    lambda_j >= 0,   P' lambda_j = Sw_j + Gam_j M,   q' lambda_j <= -(d_j + Gam_j mu),

with ``d = Dx x + Do o + d0``; the deterministic rows are ``d_j + Gam_j mu <= 0``.  The cost is
eq. (nomCost) along the nominal environment inputs ``w_hat``, scaled by ``cost_scale`` as in the
cvxpy reference.  ``x``, ``o``, ``P``, ``q`` and ``w_hat`` are Opti parameters: the problem is
built once and re-solved with new parameter values.  No speed tricks are applied on purpose.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from ..core.scenario import Scenario
from .dualized import dual_sizes, padded_admissible
from .structure import OCPStructure

#: IPOPT options used unless overridden.  ``print_level 0`` / ``sb yes`` silence IPOPT.  With
#: IPOPT's defaults (``tol = 1e-8``, ``bound_relax_factor = 1e-8``) the objective is only accurate
#: to about 1e-5 (relative) on this problem: the barrier leaves a duality gap summed over the
#: ~13,000 multiplier bounds ``lambda >= 0`` (objective about 1e-5 too high).  Tightening ``tol``
#: alone is not enough: relaxed bounds ``lambda >= -1e-8`` make the dual certificates slightly
#: invalid and the objective lands about 1e-6 below the true optimum.  The values below agree with
#: the cvxpy reference to about 5e-8 for two or three more iterations.
IPOPT_OPTIONS: dict[str, Any] = {"print_level": 0, "sb": "yes", "tol": 1e-10, "bound_relax_factor": 1e-10}

#: IPOPT return statuses (``opti.stats()["return_status"]``) mapped to the benchmark's verdicts.
_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "optimal_inaccurate",
    "Infeasible_Problem_Detected": "infeasible",
}


class CasadiOCP:
    """The fully dualized OCP in CasADi + IPOPT, built once; :meth:`solve` sets the parameters.

    Parameters
    ----------
    scenario:
        Problem data.
    feedback:
        ``False`` forces ``M = 0`` (the open-loop robust MPC).
    ipopt_options:
        IPOPT options merged over :data:`IPOPT_OPTIONS`.
    casadi_options:
        Options of CasADi's ``nlpsol`` plugin, merged over ``print_time False``.
    """

    def __init__(
        self,
        scenario: Scenario,
        feedback: bool = True,
        ipopt_options: dict[str, Any] | None = None,
        casadi_options: dict[str, Any] | None = None,
    ) -> None:
        t0 = time.perf_counter()
        self.scenario = scenario
        st = self.structure = OCPStructure(scenario, feedback=feedback)
        N, n, m, n_o = st.N, st.n, st.m, st.n_o
        nw, nW, robust, det = dual_sizes(st)
        nR = robust.size
        self.n_robust = nR

        opti = self.opti = ca.Opti()
        # parameters
        self.x = opti.parameter(n)
        self.o = opti.parameter(n_o)
        self.P = opti.parameter(nW, nw)
        self.q = opti.parameter(nW)
        self.w_hat = opti.parameter(nw)
        # policy: mu and the free entries of M, embedded in the strictly block lower triangular M
        self.mu = opti.variable(N * m)
        self.m_entries: Any = None
        M: Any = ca.DM.zeros(N * m, nw)
        if st.n_M:
            self.m_entries = opti.variable(st.n_M)
            rows, cols = st.midx[:, 0], st.midx[:, 1]
            # vec(M) (column-major, CasADi's reshape order) = E @ m_entries
            E = ca.DM.triplet(
                (cols * (N * m) + rows).tolist(), list(range(st.n_M)), ca.DM.ones(st.n_M), N * m * nw, st.n_M
            )
            M = ca.reshape(ca.mtimes(E, self.m_entries), N * m, nw)
        self._M = M
        mu = self.mu
        # one multiplier row per robust constraint row: Lam[j, :] = lambda_j'
        self.lam = opti.variable(nR, nW)
        d = ca.mtimes(ca.DM(st.Dx), self.x) + ca.mtimes(ca.DM(st.Do), self.o) + ca.DM(st.d0)
        GamR = ca.DM(st.Gam[robust])
        SwR = ca.DM(st.Sw[robust])
        d_R = d[robust.tolist()] if nR else ca.DM.zeros(0, 1)
        opti.subject_to(ca.vec(self.lam) >= 0)
        opti.subject_to(ca.vec(ca.mtimes(self.lam, self.P)) == ca.vec(SwR + ca.mtimes(GamR, M)))
        opti.subject_to(ca.mtimes(self.lam, self.q) + d_R + ca.mtimes(GamR, mu) <= 0)
        if det.size:
            opti.subject_to(d[det.tolist()] + ca.mtimes(ca.DM(st.Gam[det]), mu) <= 0)
        # cost eq. (nomCost) along the nominal trajectory
        u_hat = mu + ca.mtimes(M, self.w_hat)
        x_hat = ca.mtimes(ca.DM(st.Abar), self.x) + ca.mtimes(ca.DM(st.Bbar), u_hat)
        J = ca.mtimes([x_hat.T, ca.DM(st.Qbar), x_hat]) + ca.mtimes([u_hat.T, ca.DM(st.Rbar), u_hat])
        # the cost is scaled per solve to about 1 (a parameter): a fixed scale from x0 (J ~ 1e4) would leave
        # IPOPT's tolerance far above the objective near the origin (J ~ 0.05)
        self.cost_scale = opti.parameter()
        self.J = J
        opti.minimize(self.cost_scale * J)
        self.ipopt_options = {**IPOPT_OPTIONS, **(ipopt_options or {})}
        self.casadi_options = {"print_time": False, **(casadi_options or {})}
        opti.solver("ipopt", self.casadi_options, self.ipopt_options)
        self.build_time = time.perf_counter() - t0

    def size(self) -> dict[str, int]:
        """Scalar decision variables and constraint rows of the NLP."""
        return {"variables": int(self.opti.nx), "constraints": int(self.opti.ng)}

    def solve(self, x: np.ndarray, o: np.ndarray, k: int, w_hat: np.ndarray | None = None) -> dict[str, Any]:
        """Solve at ``(x, o, k)``; ``solve_time`` includes setting the parameter values."""
        x = np.asarray(x, float)
        o = np.asarray(o, float)
        W = self.scenario.admissible.build(k, o)
        if w_hat is None:
            w_hat = self.scenario.nominal_chooser(W)
        w_hat = np.asarray(w_hat, float)
        P, q = padded_admissible(self.scenario, k, o)
        opti = self.opti
        t0 = time.perf_counter()
        opti.set_value(self.x, x)
        opti.set_value(self.o, o)
        opti.set_value(self.P, P)
        opti.set_value(self.q, q)
        opti.set_value(self.w_hat, w_hat)
        st = self.structure
        ax = st.Abar @ x
        opti.set_value(self.cost_scale, 1.0 / max(1.0, float(ax @ st.Qbar @ ax)))
        try:
            sol: Any = opti.solve()
            failed = False
        except RuntimeError:
            sol = opti.debug
            failed = True
        elapsed = time.perf_counter() - t0
        stats = opti.stats()
        return_status = str(stats.get("return_status", ""))
        status = _STATUS.get(return_status, "solver_error")
        if failed and status == "optimal":  # should not happen; never report a failed solve as optimal
            status = "solver_error"
        out: dict[str, Any] = {
            "status": status,
            "return_status": return_status,
            "solve_time": elapsed,
            "iterations": int(stats.get("iter_count", 0)),
            "W": W,
            "w_hat": w_hat,
        }
        if status in ("optimal", "optimal_inaccurate"):
            mu = np.asarray(sol.value(self.mu), float).ravel()
            M = np.zeros(st.mask.shape)
            if st.n_M:
                M[st.mask] = np.asarray(sol.value(self.m_entries), float).ravel()
            out["mu"], out["M"] = mu, M
            theta = st.join(mu, M)
            out["theta"] = theta
            H, f, c0 = st.cost(x, w_hat)
            out["objective"] = st.cost_value(theta, H, f, c0)
        else:
            out["objective"] = float("nan")
        return out
