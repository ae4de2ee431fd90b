"""The exact robust OCP solved by row generation on the dualized constraints (the fast path).

Each robust row ``max_{w in W_k} a_j(theta)' w <= b_j(theta)`` is, by LP duality (the paper's
Remark on implementation, as in Goulart et al. 2006), equivalent to::

    exists lambda_j >= 0 :  P' lambda_j = a_j(theta),   q' lambda_j <= b_j(theta).

Dualizing all ~100 rows against all ~140 rows of ``W_k`` gives 13,350 variables at N = 12.  Only a
quarter of the rows are active at the optimum, so this solver keeps a *working set* ``R``:

1. solve the master QP with the rows in ``R`` dualized exactly (a relaxation of the OCP);
2. certify **every** robust row at the master's policy with :class:`~dfmpc.core.worstcase.WorstCaseOracle`
   (box bound, cached LP-duality certificate, or a HiGHS LP);
3. add the violated rows to ``R`` and repeat.

When step 2 certifies every row, the master's optimum is feasible for the full OCP and, being
the optimum of a relaxation, optimal for it: the result is exact, not approximate.  The working
set is warm-started from the previous step (rows keyed by absolute time) and from the same time
index of earlier episodes.  Only a solve with no such information (the first of an episode with no
earlier episode) dualizes every row at once; when the information says that no row was near
active (the car far from every limit, e.g. while the humans are outside the prediction sets), the
first master has no dualized row at all and step 3 adds the rows that need it.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Any, Hashable, Literal

import numpy as np
import scipy.sparse as sp

from ..core.prediction import AdmissibleSet
from ..core.scenario import Scenario
from ..core.worstcase import RowCheck, WorstCaseOracle
from .qp import QPResult, QPSettings, solve_qp
from .structure import OCPStructure
from .warmstart import COLD, WarmStart

log = logging.getLogger("dfmpc.ocp")

Objective = Literal["mpc", "filter"]


@dataclass
class RowGenSettings:
    """Settings of the row-generation solver.

    Attributes
    ----------
    tol:
        Acceptance tolerance of the independent certification of every robust row (floating-point
        noise only) [constraint units: m, m/s, m/s^2].
    backoff:
        The master tightens every row by this amount, so that the QP solver's own tolerance
        (``QPSettings.eps_abs``) cannot turn into a violation: accepted policies keep a margin of
        about ``backoff``.  The optimal cost moves by (multiplier x backoff), and an end of the
        shield's safe interval by (backoff / its sensitivity to the limiting row); keep it small
        against the 1e-5 to which the shield must match the exact projection.
    max_rounds:
        Master solves per OCP before giving up with ``"max_iterations"``.
    near_active:
        Rows whose certified margin is below this value stay in the warm working set.
    degenerate_radius, inflation:
        A failed solve on an admissible set with Chebyshev radius below ``degenerate_radius`` is
        retried on the set inflated by ``inflation`` [m, m/s, m/s^2], see :meth:`RowGenerationOCP.solve`.
    filter_regularization:
        Weight ``eps`` of the safety filter's regularizer ``eps ||theta_rest - theta_candidate||^2``
        (every policy entry except ``u_0``): the rest of the plan becomes unique and the QP strongly
        convex.  The regularizer pulls the filtered ``u_0`` of a safe proposal away from it by about
        ``eps``; it must stay well inside ``backoff`` so that the proposal itself can be certified
        without a second QP (see :meth:`~dfmpc.controllers.dfmpc.DFMPCController.act`).
    support:
        ``"rows"`` (default): the policy's gains react only to the environment inputs that reach a
        constraint row, and each dualized row gets multipliers only on the rows of ``W_k`` among
        those inputs (:class:`~dfmpc.ocp.structure.OCPStructure`, ``support``).  Both keep the
        certificate: the policies are the paper's, and the dual describes a set that contains
        ``W_k``'s projection, so a master's answer is conservative, and every accepted policy is
        still certified row by row over the whole ``W_k``.  Optimality is then that of the
        restricted formulation (docs/speed.md measures its cost against ``"full"``); a master that
        is infeasible only in it is solved again with every multiplier.  Where every environment
        input reaches a row (the paper's platoon) both give the same problem.  ``"full"``: the
        paper's formulation.
    anchor:
        Weight of a proximal term ``||M - M_candidate||^2`` (scaled cost units): it keeps the gains,
        which the cost leaves free in most directions, near a feasible policy, so that rows outside
        the working set are rarely violated.  It moves the optimal cost by at most about
        ``anchor * ||M* - M_candidate||^2``.
    """

    tol: float = 1e-9
    backoff: float = 1e-6
    max_rounds: int = 12
    near_active: float = 1e-3
    degenerate_radius: float = 1e-6
    inflation: float = 1e-7
    filter_regularization: float = 1e-9
    anchor: float = 1e-8
    support: Literal["rows", "full"] = "rows"
    qp: QPSettings = field(default_factory=QPSettings)


def master_objective(
    st: OCPStructure,
    settings: RowGenSettings,
    query: _Query,
    anchor: np.ndarray | None,
    H: np.ndarray,
    f: np.ndarray,
    scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The master's objective ``theta' H_obj theta + 2 f_obj' theta`` (before scaling by ``scale``)."""
    if query.objective == "filter":
        if query.proposal is None:
            raise ValueError("proposal: expected the proposed input for objective='filter', received None")
        # ||u_0 - a||^2 + eps ||theta_rest - anchor_rest||^2: the regularizer does not involve
        # u_0, so a safe proposal comes back exactly (u_0 = a) and an unsafe one is projected;
        # it makes the rest of the plan unique (the closest to the candidate) and the QP
        # strongly convex.  (Everything is divided by `scale` because the master multiplies by it.)
        a = np.atleast_1d(np.asarray(query.proposal, float))
        m = st.m
        eps = settings.filter_regularization
        center = np.zeros(st.n_theta) if anchor is None else np.asarray(anchor, float)
        H_obj = np.diag(np.full(st.n_theta, eps / scale))
        f_obj = -(eps / scale) * center
        H_obj[:m, :m] = np.eye(m) / scale
        f_obj[:m] = -a / scale
        return H_obj, f_obj
    if anchor is None or settings.anchor <= 0 or not st.n_M:
        return H, f
    # tiny proximal term on the feedback gains towards a feasible policy (the candidate): the
    # cost does not depend on the gains in most directions, and without an anchor the
    # relaxation may return gains that violate rows outside the working set
    rho = settings.anchor / scale
    H_obj, f_obj = H.copy(), f.copy()
    idx = np.arange(st.n_mu, st.n_theta)
    H_obj[idx, idx] += rho
    f_obj[idx] -= rho * np.asarray(anchor)[idx]
    return H_obj, f_obj


def master_qp(
    st: OCPStructure,
    det: np.ndarray,
    backoff: float,
    R: np.ndarray,
    P: np.ndarray,
    q: np.ndarray,
    d: np.ndarray,
    cuts: list[tuple[int, np.ndarray]] | None,
    columns: np.ndarray | None = None,
) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, int]:
    """The master's constraints in ``z = (theta, lambda_1, ..., lambda_|R|)``: ``(Aeq, beq, Gin, hin,
    number of multipliers)``.  Each row ``j`` of ``R`` is dualized against ``{w : P w <= q}``
    (``P' lambda_j = a_j(theta)``, ``q' lambda_j <= b_j(theta)``, module docstring), the deterministic
    rows ``det`` act on ``mu`` only, and ``cuts`` are cutting planes of rows outside ``R`` at known
    points of ``W``; every inequality is tightened by ``backoff``.  ``columns`` (the structure's
    ``columns`` under ``support="rows"``) keeps the dual equalities of those columns of ``w`` only:
    ``P`` must then be zero outside them, as ``a_j(theta)`` is."""
    nR, nW = R.size, P.shape[0]
    n_mu, n_M, n_th = st.n_mu, st.n_M, st.n_theta
    n_z = n_th + nR * nW
    Aeq, beq = _dual_equalities(st, R, P, n_z, columns)
    # inequalities  q' lambda_j + Gam_j mu <= -d_j - backoff ; deterministic rows on mu only
    Gmu = np.vstack([st.Gam[R, :n_mu], st.Gam[det, :n_mu]])
    Gtop = sp.hstack([sp.csr_matrix(Gmu), sp.csr_matrix((nR + det.size, n_M))], format="csr")
    qblock = sp.vstack(
        [
            sp.kron(sp.eye(nR, format="csr"), sp.csr_matrix(q[None, :]), format="csr"),
            sp.csr_matrix((det.size, nR * nW)),
        ],
        format="csr",
    )
    Gin = sp.hstack([Gtop, qblock], format="csc")
    hin = np.concatenate([-d[R] - backoff, -d[det] - backoff])
    if cuts:
        # cutting planes  d_j + Gam_j (mu + M w) + Sw_j w <= 0  at known points w of W
        js = np.array([j for j, _ in cuts], dtype=int)
        ws = np.array([w for _, w in cuts])
        C = np.zeros((js.size, n_z))
        C[:, :n_mu] = st.Gam[js, :n_mu]
        if n_M:
            C[:, n_mu:n_th] = st.Gam_t[js] * ws[:, st.midx[:, 1]]
        Gin = sp.vstack([Gin, sp.csr_matrix(C)], format="csc")
        hin = np.concatenate([hin, -d[js] - np.einsum("ij,ij->i", st.Sw[js], ws) - backoff])
    return Aeq, beq, Gin, hin, nR * nW


def _dual_equalities(
    st: OCPStructure, R: np.ndarray, P: np.ndarray, n_z: int, columns: np.ndarray | None = None
) -> tuple[sp.csc_matrix, np.ndarray]:
    """``P' lambda_j - Dm_j m = Sw_j`` for every row ``j`` of ``R`` (``m``: the gains' entries), over
    the columns of ``w`` in ``columns`` (all when ``None``)."""
    Sw = st.Sw[R]
    place = st.midx[:, 1]
    if columns is not None:
        P, Sw = P[:, columns], Sw[:, columns]
        place = np.cumsum(columns)[place] - 1  # a gain's column among the kept ones
    nR, nw = R.size, P.shape[1]
    n_mu, n_M, n_th = st.n_mu, st.n_M, st.n_theta
    if n_M:
        Gt = st.Gam_t[R]  # (nR, n_M)
        rows = (np.arange(nR)[:, None] * nw + place[None, :]).ravel()
        cols = np.tile(n_mu + np.arange(n_M), nR)
        vals = -Gt.ravel()
        keep = vals != 0
        Dm = sp.csc_matrix((vals[keep], (rows[keep], cols[keep])), shape=(nR * nw, n_z))
    else:
        Dm = sp.csc_matrix((nR * nw, n_z))
    lam_block = sp.kron(sp.eye(nR, format="csr"), sp.csr_matrix(P.T), format="csr")
    Aeq = Dm + sp.hstack([sp.csr_matrix((nR * nw, n_th)), lam_block], format="csc")
    return Aeq, Sw.ravel()


def multiplier_rows(W: AdmissibleSet) -> np.ndarray:
    """Rows of ``W`` that get a multiplier: a row whose bound over ``W``'s box is below its
    right-hand side can never be active (it is implied by the box rows), so it is left out."""
    box = np.maximum(W.P * W.lower, W.P * W.upper).sum(axis=1)
    Wrows = np.flatnonzero(box > W.q - 1e-12)
    return Wrows if Wrows.size else np.arange(W.P.shape[0])


def supported_rows(W: AdmissibleSet, Wrows: np.ndarray, columns: np.ndarray | None) -> np.ndarray:
    """The rows of ``Wrows`` that involve only ``columns`` of ``w`` (all rows when ``None``): a dual over
    them describes a set containing ``W``'s projection onto those columns."""
    if columns is None:
        return Wrows
    return Wrows[~np.any(W.P[Wrows][:, ~columns] != 0, axis=1)]


@dataclass
class _Rounds:
    """The state of one row generation: the working set, the known worst cases of rows outside it,
    and the verdict so far."""

    R: np.ndarray
    known: dict[int, np.ndarray]
    status: str = "max_iterations"
    theta: np.ndarray | None = None
    check: RowCheck | None = None
    retried_full: bool = False
    #: every row of W_k gets multipliers (``support="full"``, or after an infeasible restricted master)
    all_multipliers: bool = False


@dataclass
class MasterOutcome:
    status: str
    theta: np.ndarray | None
    objective: float
    check: RowCheck | None
    W: AdmissibleSet
    w_hat: np.ndarray
    info: dict[str, Any]


class RowGenerationOCP:
    """Exact DFMPC OCP (or its open-loop variant) solved by row generation.

    Parameters
    ----------
    scenario:
        Problem data.
    feedback:
        DFMPC policy (``True``) or one open-loop input sequence (``False``).
    settings:
        :class:`RowGenSettings`.
    """

    def __init__(self, scenario: Scenario, feedback: bool = True, settings: RowGenSettings | None = None) -> None:
        self.scenario = scenario
        self.settings = settings or RowGenSettings()
        self.structure = OCPStructure(scenario, feedback=feedback, support=self.settings.support)
        #: the columns of w that the multipliers cover (None: all of them)
        cols = self.structure.columns
        self._columns: np.ndarray | None = None if cols.all() else cols
        self.oracle = WorstCaseOracle(tol=self.settings.tol, columns=self._columns)

        #: rows near active at the previous step; ``None`` after a reset (no information yet)
        self._warm: set[Hashable] | None = None
        self._by_time: dict[int, set[Hashable]] = {}
        self._robust_idx = np.flatnonzero(self.structure.robust)
        self._det_idx = np.flatnonzero(self.structure.deterministic)
        self._labels_cache: dict[int, list[Hashable]] = {}

    # ------------------------------------------------------------------ warm start
    def reset_warm_start(self) -> None:
        """Forget the working set of the previous step (the per-time cache is kept)."""
        self._warm = None

    def forget(self) -> None:
        """Forget every warm start and certificate."""
        self._warm = None
        self._by_time.clear()
        self.oracle.clear()

    def warm_state(self) -> Any:
        """A copy of every warm-start cache (working sets, supports, certificates).  Their entries are
        never changed in place (a solve replaces them), so copies of the containers suffice."""
        warm = None if self._warm is None else frozenset(self._warm)
        return warm, {k: frozenset(v) for k, v in self._by_time.items()}, self.oracle.state()

    def set_warm_state(self, state: Any) -> None:
        """Restore :meth:`warm_state`: later solves then do exactly the same work as after it."""
        warm, by_time, oracle_state = state
        self._warm = None if warm is None else set(warm)
        self._by_time = {k: set(v) for k, v in by_time.items()}
        self.oracle.set_state(oracle_state)

    def labels(self, k: int) -> list[Hashable]:
        if k not in self._labels_cache:
            self._labels_cache[k] = self.structure.labels(k)
        return self._labels_cache[k]

    # ------------------------------------------------------------------ master QP
    multiplier_rows = staticmethod(multiplier_rows)

    def _master(
        self,
        R: np.ndarray,
        W: AdmissibleSet,
        Wrows: np.ndarray,
        d: np.ndarray,
        H: np.ndarray,
        f: np.ndarray,
        scale: float,
        cuts: list[tuple[int, np.ndarray]] | None = None,
        fixed_u0: np.ndarray | None = None,
        settings: QPSettings | None = None,
        restricted: bool = False,
    ) -> QPResult:
        """The master QP with the rows ``R`` dualized against the rows ``Wrows`` of ``W`` (:func:`master_qp`);
        ``restricted``: ``Wrows`` are :func:`supported_rows`, and the duals cover their columns only."""
        columns = self._columns if restricted else None
        st, Pw, qw = self.structure, W.P[Wrows], W.q[Wrows]
        Aeq, beq, Gin, hin, n_lam = master_qp(st, self._det_idx, self.settings.backoff, R, Pw, qw, d, cuts, columns)
        n_th = self.structure.n_theta
        Pq = sp.block_diag([sp.csr_matrix(2 * scale * H), sp.csr_matrix((n_lam, n_lam))], format="csc")
        cq = np.concatenate([2 * scale * f, np.zeros(n_lam)])
        lo = np.concatenate([np.full(n_th, -np.inf), np.zeros(n_lam)])
        hi = None
        if fixed_u0 is not None:  # u_0 = mu_0 pinned (the shield's "is this input safe?" question)
            hi = np.full(n_th + n_lam, np.inf)
            lo[: self.structure.m] = fixed_u0
            hi[: self.structure.m] = fixed_u0
        return solve_qp(Pq, cq, Aeq, beq, Gin, hin, lo, hi, settings or self.settings.qp)

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        x: np.ndarray,
        o: np.ndarray,
        k: int,
        objective: Objective = "mpc",
        proposal: np.ndarray | None = None,
        warm: WarmStart = COLD,
        W: AdmissibleSet | None = None,
        w_hat: np.ndarray | None = None,
        fixed_u0: np.ndarray | None = None,
    ) -> MasterOutcome:
        """Solve the OCP at ``(x(k), o(k), k)``; see the module docstring.

        ``objective="filter"`` solves the predictive safety filter ``min ||u_0 - proposal||^2 + eps J``
        over the same policy set.  ``warm`` holds the hints of the step's candidate check
        (:class:`~dfmpc.ocp.warmstart.WarmStart`): rows to dualize, known points of ``W_k`` by row
        label (rows outside the working set get a cutting plane at them, which keeps the relaxation
        exact) and a feasible policy for the proximal term of ``settings.anchor``; they change the
        work, never the result.  ``fixed_u0`` pins the first input (status ``"infeasible"`` when no
        policy in Pi_k starts with it).

        **Degenerate admissible sets.**  Extreme environment trajectories can leave ``W_k`` without
        an interior (Chebyshev radius about 0, implicit equalities); interior-point solvers may
        then fail on a feasible problem.  When a solve fails numerically on such a set, it is
        retried once robustly against the slightly inflated set ``{w : P w <= q + eps}``, which
        contains ``W_k``: the answer is a valid (eps-conservative) robust policy, certified over
        the inflated set.  If that fails too, the caller falls back to the candidate.
        """
        if W is None:
            W = self.scenario.admissible.build(k, o)
        if w_hat is None:
            w_hat = self.scenario.nominal_chooser(W)
        query = _Query(x, o, k, objective, proposal, fixed_u0)
        out = self._solve_on(query, warm, W, w_hat)
        if out.status in ("solver_error", "max_iterations", "numerical_check_failed") and fixed_u0 is None:
            _, radius = W.chebyshev()
            out.info["chebyshev_radius"] = radius
            if radius <= self.settings.degenerate_radius:
                eps = self.settings.inflation
                inflated = dataclasses.replace(W, q=W.q + eps)
                log.info(
                    "k=%d: %s on a degenerate admissible set (radius %.1e); retrying on W + %.0e",
                    k,
                    out.status,
                    radius,
                    eps,
                )
                retry = self._solve_on(query, warm, inflated, w_hat)
                retry.info.update(degenerate=True, first_status=out.status, inflation=eps, chebyshev_radius=radius)
                return retry
        return out

    def _working_set(
        self, query: _Query, warm: WarmStart, labels: list[Hashable]
    ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """The rows dualized in the first master (warm start) and the known points of the others."""
        robust = self._robust_idx
        wanted = (self._warm or set()) | self._by_time.get(query.k, set()) | warm.rows
        informed = self._warm is not None or query.k in self._by_time or warm.informed
        if wanted or (informed and query.objective == "mpc"):
            # the rows that were near active.  None of them for the MPC means that its unconstrained
            # optimum was feasible: start from it (one small master, and step 3 adds any row that
            # needs it).  The filter's unconstrained optimum is the raw proposal with an arbitrary
            # plan, which violates many rows: it starts from every row instead.
            R = np.array([j for j in robust if labels[j] in wanted], dtype=int)
        else:
            # nothing is known about this problem: dualize every row (one master, usually final)
            R = robust.copy()
        lab_index = {labels[j]: int(j) for j in robust}
        known = {lab_index[key]: w for key, w in warm.points.items() if key in lab_index}
        return R, known

    def _solve_on(self, query: _Query, warm: WarmStart, W: AdmissibleSet, w_hat: np.ndarray) -> MasterOutcome:
        """Row generation: master QP on the working set, certification of every row, repeat."""
        st = self.structure
        x, o, k = query.x, query.o, query.k
        t0 = time.perf_counter()
        info: dict[str, Any] = {"rounds": 0, "lp_calls": 0, "qp_iterations": 0, "qp_time": 0.0}
        H, f, c0 = st.cost(x, w_hat)
        scale = 1.0 / max(1.0, c0)
        H_obj, f_obj = master_objective(self.structure, self.settings, query, warm.anchor, H, f, scale)
        d = st.d(x, o)
        labels = self.labels(k)
        Wrows = self.multiplier_rows(W)
        R, known = self._working_set(query, warm, labels)
        info["warm_rows"] = int(R.size)
        qp_settings = self.settings.qp
        fixed_u0 = query.fixed_u0
        if fixed_u0 is not None:
            # a wrong "infeasible" only sends the shield to its projection, which is safe anyway
            # (and a proposal on the boundary of the safe set makes the pinned problem degenerate:
            # give up early rather than iterate for long)
            qp_settings = dataclasses.replace(qp_settings, confirm_infeasible=False, fallbacks=(), max_iter=60)
            fixed_u0 = np.atleast_1d(np.asarray(fixed_u0, float))
        run = _Rounds(R, known, all_multipliers=self._columns is None)
        supported = supported_rows(W, Wrows, self._columns)
        for rnd in range(self.settings.max_rounds):
            info["rounds"] = rnd + 1
            in_R = set(run.R.tolist())
            cuts = [(j, w) for j, w in run.known.items() if j not in in_R]
            rows, restricted = (Wrows, False) if run.all_multipliers else (supported, True)
            res = self._master(
                run.R,
                W,
                rows,
                d,
                H_obj,
                f_obj,
                scale,
                cuts,
                fixed_u0=fixed_u0,
                settings=qp_settings,
                restricted=restricted,
            )
            info["qp_iterations"] += res.iterations
            info["qp_time"] += res.solver_time
            info["solver"] = res.solver
            info["attempts"] = res.attempts
            done = (
                self._certify_round(run, res, query, W, labels, info) if res.ok else self._failed(run, res, query, info)
            )
            if done:
                break
        info["working_rows"] = int(run.R.size)
        info["solve_time"] = time.perf_counter() - t0
        if run.status != "optimal" or run.theta is None or run.check is None:
            return MasterOutcome(run.status, None, float("nan"), run.check, W, w_hat, info)
        info["active_rows"] = self._remember(k, labels, -run.check.value)
        return MasterOutcome("optimal", run.theta, st.cost_value(run.theta, H, f, c0), run.check, W, w_hat, info)

    def _failed(self, run: _Rounds, res: QPResult, query: _Query, info: dict[str, Any]) -> bool:
        """A master that did not solve: retry with every multiplier (the restricted dual is conservative:
        only the full one proves the OCP infeasible), or once with every row dualized (a numerical
        failure on part of the rows), else stop with its status.  ``True`` when the rounds end."""
        robust = self._robust_idx
        if res.status == "infeasible" and not run.all_multipliers:
            run.all_multipliers = info["all_multipliers"] = True
            log.info("k=%d: master infeasible with the multipliers on the rows' inputs; retrying with all", query.k)
            return False
        if res.status != "infeasible" and query.fixed_u0 is None and not run.retried_full and run.R.size < robust.size:
            # the master with every row dualized is better conditioned on thin admissible sets (one retry)
            run.retried_full = True
            info["retried_on_all_rows"] = res.status
            log.info("k=%d: master %s on %d of %d rows; retrying on all", query.k, res.status, run.R.size, robust.size)
            run.R = robust.copy()
            return False
        run.status, run.theta = res.status, None  # an infeasible relaxation: an infeasible OCP
        return True

    def _certify_round(
        self, run: _Rounds, res: QPResult, query: _Query, W: AdmissibleSet, labels: list[Hashable], info: dict[str, Any]
    ) -> bool:
        """Certify every robust row at the master's policy: accept it, add the violated rows, or (rows
        of the working set violated) retry on all rows once.  ``True`` when the rounds end."""
        st, robust = self.structure, self._robust_idx
        assert res.x is not None
        run.theta = res.x[: st.n_theta]
        A_rows, b_rows = st.rows_at(run.theta, query.x, query.o)
        check = self.oracle.check(W, A_rows[robust], b_rows[robust], [labels[j] for j in robust])
        run.check = check
        info["lp_calls"] += check.lp_calls
        for i_, w in check.witness.items():
            run.known[int(robust[i_])] = w
        bad = robust[~check.ok]
        if bad.size == 0:
            # deterministic rows are exact in the master up to solver tolerance: verify them too
            det = self._det_idx
            if det.size and np.max(-b_rows[det]) > self.settings.tol:
                run.status, run.theta = "numerical_check_failed", None
            else:
                run.status = "optimal"
            return True
        new = np.setdiff1d(bad, run.R)
        if new.size == 0:
            # rows already dualized came out violated: the QP answer is not accurate enough
            if not run.retried_full:
                run.retried_full = True
                log.info(
                    "k=%d: dualized rows violated by %.2e after the master; retrying", query.k, check.max_violation
                )
                run.R = robust.copy()
                return False
            run.status, run.theta = "numerical_check_failed", None
            info["max_violation"] = check.max_violation
            return True
        run.R = np.union1d(run.R, new)
        return False

    def remember(self, k: int, margins: np.ndarray) -> int:
        """Warm start for the next step from certified lower bounds on every row's margin (all rows,
        :class:`~dfmpc.ocp.structure.OCPStructure` order) under the policy applied at ``k``, when no QP
        ran (an answer of the safety filter's slice).  Returns the number of near-active rows."""
        return self._remember(k, self.labels(k), np.asarray(margins, float)[self._robust_idx])

    def _remember(self, k: int, labels: list[Hashable], margins: np.ndarray) -> int:
        """Warm start for the next step: rows that are active or nearly so, under both their
        absolute-time label (the same constraint one step later) and their relative label (the same
        position in the horizon, e.g. the last steps before the terminal set).  Returns their count."""
        robust = self._robust_idx
        near_mask = (margins <= self.settings.near_active) | np.isnan(margins)
        near = robust[near_mask]
        keep = {labels[j] for j in near}
        nxt = self.labels(k + 1)
        keep |= {nxt[j] for j in near}
        self._warm = keep
        self._by_time[k] = {labels[j] for j in near}
        return int(np.count_nonzero(margins <= self.settings.near_active))


@dataclass(frozen=True)
class _Query:
    """One solve's problem besides its admissible set and warm start (see :meth:`RowGenerationOCP.solve`)."""

    x: np.ndarray
    o: np.ndarray
    k: int
    objective: Objective
    proposal: np.ndarray | None
    fixed_u0: np.ndarray | None
