"""do-mpc's own multi-stage MPC on the project's scenario tree (the optional extra ``[dompc]``).

:class:`DompcMultistageMPC` builds the problem of :class:`~dfmpc.controllers.baselines.MultistageMPC`
(``n_robust = 1``) in do-mpc 5.x and solves it with do-mpc's NLP (CasADi + IPOPT), so the two can be
compared on the same states (``benchmarks/dompc_compare.py``, ``docs/dompc.md``).

What stock do-mpc expresses, and what it needs help with:

* **The branches.** do-mpc branches on the values of uncertain parameters and holds a branch's value
  for the whole horizon.  Held at the vertices of ``V``, the humans' extreme accelerations drive
  them out of the prediction sets ``O(t)`` (the leader reverses after 4 s of braking), and the tree
  is infeasible from the paper's initial state (as is the project's own tree with
  ``project=False``).  The project's tree projects each branch trajectory onto the admissible set
  ``W_k``, a trajectory that changes at every step.  Here that trajectory enters do-mpc as
  time-varying parameters (one per branch), and the uncertain parameter is the branch index: the
  environment input of branch ``b`` at stage ``t`` is ``sum_j L_j(p) w_{j,t}`` with the Lagrange
  indicators ``L_j`` of the integers ``0..B-1`` (exactly ``w_{b,t}`` at ``p = b``).
* **The terminal set.** do-mpc's ``set_nl_cons`` holds at stages ``0..N-1`` and its terminal
  constraints are box bounds only (``terminal_bounds``; its source marks general terminal
  constraints as a TODO).  The polytope ``X_f`` and the state rows at stages ``1..N-1`` (stage 0 is
  data) are added through do-mpc's documented manual route, ``prepare_nlp`` then ``create_nlp``.
* **Robust horizon.** Only ``n_robust = 1``: with a longer robust horizon a branch's projected
  trajectory depends on choices that do-mpc has not made yet at the stage where it applies.

The closed loop is the baselines' (:class:`~dfmpc.controllers.baselines.BaselineController`): a
failed solve applies the shifted previous plan, logged as a fallback.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from ..core.errors import ValidationError
from ..core.scenario import Scenario, load_scenario
from ..ocp.solution import Solution
from ..ocp.structure import OCPStructure
from .base import validate_measurement
from .baselines import MultistageMPC, open_loop_solution


def _do_mpc() -> Any:
    try:
        with warnings.catch_warnings():  # its optional ONNX and OPC UA parts warn on import
            warnings.simplefilter("ignore")
            import do_mpc
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ValidationError(
            "controller", "do-mpc installed (pip install 'dfmpc[dompc]')", "multistage-dompc without do-mpc"
        ) from exc
    return do_mpc


def _indicators(p: Any, count: int) -> list[Any]:
    """Lagrange polynomials ``L_j`` of the integers ``0..count-1``: ``L_j(b) = [j == b]``."""
    out = []
    for j in range(count):
        term: Any = 1.0
        for c in range(count):
            if c != j:
                term = term * (p - c) / (j - c)
        out.append(term)
    return out


class DompcMultistageMPC:
    """The project's multi-stage MPC (``n_robust = 1``, projected branches) solved by do-mpc.

    Parameters
    ----------
    scenario:
        The problem data.
    tol:
        IPOPT's tolerance (``ipopt.tol``); the constraint tolerance is the same.
    """

    name = "multistage-dompc"

    def __init__(self, scenario: Scenario | str = "paper", tol: float = 1e-8) -> None:
        self.scenario = sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
        if not (isinstance(tol, float) and 0 < tol < 1):
            raise ValidationError("tol", "a float in (0, 1)", tol)
        self.tree = MultistageMPC(sc, n_robust=1, project=True)  # the branches, projected onto W_k
        self.structure = OCPStructure(sc, feedback=False)
        self.n_branches = len(self.tree.branches)
        self._W: np.ndarray = np.zeros((sc.N, self.n_branches * sc.m_o))
        self.mpc = self._build(tol)
        self._initial_guess = False

    # ------------------------------------------------------------------ problem
    def _build(self, tol: float) -> Any:
        import casadi

        do_mpc = _do_mpc()
        sc, B = self.scenario, self.n_branches

        def mat(a: np.ndarray, v: Any) -> Any:
            return casadi.mtimes(casadi.DM(a), v)

        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", shape=(sc.n_x, 1))
        o = model.set_variable("_x", "o", shape=(sc.n_o, 1))
        u = model.set_variable("_u", "u", shape=(sc.m, 1))
        W = model.set_variable("_tvp", "W", shape=(B * sc.m_o, 1))
        p = model.set_variable("_p", "branch")
        w = sum(L * W[j * sc.m_o : (j + 1) * sc.m_o] for j, L in enumerate(_indicators(p, B)))
        model.set_rhs("x", mat(sc.A, x) + mat(sc.B, u))
        model.set_rhs("o", mat(sc.T, o) + mat(sc.S, w))
        model.set_expression("lterm", casadi.mtimes(x.T, mat(sc.Q, x)) + casadi.mtimes(u.T, mat(sc.R, u)))
        model.set_expression("mterm", casadi.mtimes(x.T, mat(self.structure.P_f, x)))
        model.setup()

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = sc.N
        mpc.settings.n_robust = 1
        mpc.settings.t_step = 1.0
        mpc.settings.store_full_solution = False
        mpc.settings.store_lagr_multiplier = False
        mpc.settings.store_solver_stats = ["success", "t_wall_total", "iter_count"]  # numbers only
        mpc.settings.supress_ipopt_output()
        # IPOPT's "acceptable" stop would pass rows broken by up to acceptable_constr_viol_tol (1e-2 by
        # default) as a success: only Solve_Succeeded counts (solve), and the acceptable level is ours
        mpc.settings.nlpsol_opts.update(
            {
                "ipopt.tol": tol,
                "ipopt.constr_viol_tol": tol,
                "ipopt.acceptable_tol": tol,
                "ipopt.acceptable_constr_viol_tol": tol,
            }
        )
        mpc.set_objective(lterm=model.aux["lterm"], mterm=model.aux["mterm"])
        mpc.set_rterm(u=0.0)
        mpc.set_uncertainty_values(branch=np.arange(B, dtype=float))
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(self._tvp_now)
        mpc.prepare_nlp()
        self._add_constraints(mpc)
        mpc.create_nlp()
        return mpc

    def _add_constraints(self, mpc: Any) -> None:
        """``u_t in U`` (t = 0..N-1), ``F x_t + G o_t <= g`` (t = 1..N-1) and ``x_N in X_f`` on every
        node of the tree, appended to do-mpc's NLP."""
        import casadi

        sc, st = self.scenario, self.structure
        opt_x = mpc.opt_x_unscaled  # physical units (do-mpc's own nl_cons use these too)

        def mat(a: np.ndarray, v: Any) -> Any:
            return casadi.mtimes(casadi.DM(a), v)

        rows: list[Any] = []
        bounds: list[np.ndarray] = []
        for t in range(sc.N):
            for s in range(1 if t == 0 else self.n_branches):
                u_t = opt_x["_u", t, s]
                rows.append(mat(sc.U.H, u_t))
                bounds.append(sc.U.h)
        for t in range(1, sc.N + 1):
            for s in range(self.n_branches):
                z = opt_x["_x", t, s, -1]  # (x, o), in the model's order
                x_t, o_t = z[: sc.n_x], z[sc.n_x :]
                if t < sc.N:
                    rows.append(mat(sc.F, x_t) + mat(sc.G, o_t))
                    bounds.append(sc.g)
                else:
                    rows.append(mat(st.X_f.H, x_t))
                    bounds.append(st.X_f.h)
        expr = casadi.vertcat(*rows)
        mpc.nlp_cons.append(expr)
        mpc.nlp_cons_lb.append(np.full(expr.shape[0], -np.inf))
        mpc.nlp_cons_ub.append(np.concatenate(bounds))

    def _tvp_now(self, _t: float) -> Any:
        for t in range(self.scenario.N + 1):
            self._tvp["_tvp", t, "W"] = self._W[min(t, self.scenario.N - 1)]
        return self._tvp

    def reset(self) -> None:
        """A fresh episode: do-mpc's history cleared and IPOPT's next start from the initial guess
        (``reset_history`` alone keeps the last solution as the warm start, so an episode would depend
        on the episodes before it)."""
        self.mpc.reset_history()
        self.mpc.u0 = np.zeros((self.scenario.m, 1))
        self._initial_guess = False

    # ------------------------------------------------------------------ solve
    def solve(self, x: Any, o: Any, k: int = 0) -> Solution:
        x, o, k = validate_measurement(self.scenario, x, o, k)
        t0 = time.perf_counter()
        sc, B = self.scenario, self.n_branches
        ws = self.tree.branch_inputs(self.scenario.admissible.build(k, o))
        if not ws:
            return Solution.failure("empty_admissible_set", sc.m, time.perf_counter() - t0, k)
        self._W = np.stack(ws).reshape(B, sc.N, sc.m_o).transpose(1, 0, 2).reshape(sc.N, B * sc.m_o)
        z0 = np.concatenate([x, o]).reshape(-1, 1)
        if not self._initial_guess:
            self.mpc.x0 = z0
            self.mpc.set_initial_guess()
            self._initial_guess = True
        u0 = np.asarray(self.mpc.make_step(z0), float).ravel()
        stats = self.mpc.solver_stats
        elapsed = time.perf_counter() - t0
        info = {
            "branches": B,
            "iterations": int(stats.get("iter_count", -1)),
            "solver": "do-mpc/IPOPT",
            "ipopt_status": stats.get("return_status"),
        }
        if not stats.get("success", False) or stats.get("return_status") != "Solve_Succeeded":
            status = "infeasible" if "Infeasible" in str(stats.get("return_status")) else "solver_error"
            self.mpc.u0 = np.zeros((sc.m, 1))  # start the next solve afresh, not from a failed iterate
            self._initial_guess = False
            return Solution.failure(status, sc.m, elapsed, k, **info)
        plans = self.branch_plans()
        st = self.structure
        objective = float(np.mean([st.cost_value(plan, *st.cost(x, w)) for plan, w in zip(plans, ws)]))
        return open_loop_solution(st, plans[0], u0, (x, o, k), ws[0], objective, elapsed, info)

    def branch_plans(self) -> list[np.ndarray]:
        """Every branch's input sequence ``(u_0, ..., u_{N-1})`` of the last solve (``u_0`` shared)."""
        sol = self.mpc.opt_x_num_unscaled
        out = []
        for b in range(self.n_branches):
            seq = [np.asarray(sol["_u", t, 0 if t == 0 else b], float).ravel() for t in range(self.scenario.N)]
            out.append(np.concatenate(seq))
        return out
