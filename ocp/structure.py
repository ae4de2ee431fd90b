"""The robust rows, the policy parameterisation and the cost of the OCP (eq. OCP), as matrices.

Everything the formulations share is written once here, in the disturbance coordinates
``w = (v_0, ..., v_{N-1})`` of :mod:`dfmpc.core.prediction`:

* **Policy** ``u = mu + M w`` with ``M`` strictly block lower triangular (eq. inputParam2); the
  free entries of ``M`` are listed by ``mask``.  The state-feedback policy ``u = c + K o``
  (eq. inputParam) defines the same set of input maps when ``S`` has full column rank, and
  :func:`state_feedback_from_disturbance` converts between them.
* **Robust rows.**  Every constraint of ``Pi_k`` (eq. paramSet) is a row
  ``d_j + Gam_j (mu + M w) + Sw_j w <= 0`` that must hold for all ``w in W_k``:
  state rows ``F x_i + G o_i <= g`` for ``i = 1..N-1``, input rows ``u_i in U`` for
  ``i = 0..N-1`` and terminal rows ``x_N in X_f``.  ``Gam`` and ``Sw`` are constant and ``d`` is
  affine in ``(x(k), o(k))``.
* **Cost** eq. (nomCost) along the nominal trajectory ``w_hat``: ``J = theta' H theta + 2 f' theta + c``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Hashable

import numpy as np

from ..core.linear import prediction_matrices
from ..core.prediction import environment_matrices
from ..core.scenario import Scenario

STATE, INPUT, TERMINAL = "state", "input", "terminal"


@dataclass(frozen=True)
class RowInfo:
    """Where a robust row comes from: ``(group, step i, row r)``."""

    group: str
    step: int
    row: int


@dataclass
class _RowStack:
    """The blocks of the robust rows ``d_j + Gam_j (mu + M w) + Sw_j w <= 0``, gathered in order
    (``d = Dx x + Do o + d0``), and where each row comes from."""

    Gam: list[np.ndarray] = field(default_factory=list)
    Sw: list[np.ndarray] = field(default_factory=list)
    Dx: list[np.ndarray] = field(default_factory=list)
    Do: list[np.ndarray] = field(default_factory=list)
    d0: list[np.ndarray] = field(default_factory=list)
    info: list[RowInfo] = field(default_factory=list)

    def add(
        self, group: str, step: int, Gam: np.ndarray, Sw: np.ndarray, Dx: np.ndarray, Do: np.ndarray, d0: np.ndarray
    ) -> None:
        """Append the rows of one block (``group`` at ``step``), one row of ``Gam`` each."""
        self.Gam.append(Gam)
        self.Sw.append(Sw)
        self.Dx.append(Dx)
        self.Do.append(Do)
        self.d0.append(d0)
        self.info += [RowInfo(group, step, r) for r in range(Gam.shape[0])]


def row_inputs(scenario: Scenario) -> np.ndarray:
    """The environment inputs that reach a constraint row: ``r`` with ``G T^i S e_r != 0`` for some
    ``i < N`` (a boolean per column of ``S``).  The others move only environment states that no row
    of ``F x + G o <= g`` involves (in a lane, the humans beyond the automated cars' neighbours)."""
    T, S, G = (np.asarray(a, float) for a in (scenario.T, scenario.S, scenario.G))
    reach = np.zeros(S.shape[1], dtype=bool)
    power = np.eye(T.shape[0])
    for _ in range(scenario.N):
        reach |= np.any(G @ power @ S != 0, axis=0)
        power = T @ power
    return reach


class OCPStructure:
    """Constant matrices of the DFMPC OCP for one scenario and one policy class.

    Parameters
    ----------
    scenario:
        The problem data.
    feedback:
        ``True`` for the DFMPC policy (``M`` strictly lower triangular); ``False`` for one open-loop
        input sequence (``M = 0``, the robust MPC of the paper's references).
    support:
        ``"full"``: the gains may react to every environment input (the paper's class).  ``"rows"``:
        only to the environment inputs that reach a constraint row (``G T^i S e_r != 0`` for some
        ``i``; :func:`row_inputs`), e.g. the automated car's leader and follower in a lane, not the
        humans beyond them.  A subset of the paper's policies, so every policy of it is one of the
        paper's; where every input reaches a row (the paper's platoon) the two are the same.
    """

    def __init__(self, scenario: Scenario, feedback: bool = True, support: str = "full") -> None:
        self.scenario = scenario
        self.N = N = scenario.N
        self.n, self.m = scenario.n_x, scenario.m
        self.n_o, self.m_o = scenario.n_o, scenario.m_o
        self.feedback = feedback
        #: which environment inputs the gains react to (all for ``support="full"``)
        self.inputs = row_inputs(scenario) if support == "rows" else np.ones(self.m_o, dtype=bool)
        self.inputs.setflags(write=False)
        #: the same over the columns of ``w = (v_0, ..., v_{N-1})``
        self.columns = np.tile(self.inputs, N)
        term = scenario.terminal
        self.kappa, self.P_f, self.X_f = term.kappa, term.P, term.X_f
        self.Abar, self.Bbar = prediction_matrices(scenario.A, scenario.B, N)
        self.Tbar, self.Sbar = environment_matrices(scenario.T, scenario.S, N)
        rows = self._robust_rows()
        self.Gam = np.vstack(rows.Gam)
        self.Sw = np.vstack(rows.Sw)
        self.Dx = np.vstack(rows.Dx)
        self.Do = np.vstack(rows.Do)
        self.d0 = np.concatenate(rows.d0)
        self.info = rows.info
        self.n_rows = self.Gam.shape[0]
        self._set_policy(feedback)
        for arr in (self.Gam, self.Sw, self.Dx, self.Do, self.d0, self.mask):
            arr.setflags(write=False)
        self._set_cost()

    def _robust_rows(self) -> _RowStack:
        """The blocks of every robust row: state rows of steps ``1..N-1``, input rows of steps
        ``0..N-1``, then the terminal rows."""
        sc, N, n, m, n_o = self.scenario, self.N, self.n, self.m, self.n_o
        F, G, g = sc.F, sc.G, sc.g
        HU, hU = sc.U.H, sc.U.h
        Hf, hf = self.X_f.H, self.X_f.h
        nw = N * self.m_o
        rows = _RowStack()
        for i in range(1, N):  # state rows, steps 1..N-1 (step 0 is fixed data)
            Bi = self.Bbar[i * n : (i + 1) * n]
            Gam = F @ Bi
            Sw = G @ self.Sbar[i * n_o : (i + 1) * n_o]
            Dx = F @ self.Abar[i * n : (i + 1) * n]
            Do = G @ self.Tbar[i * n_o : (i + 1) * n_o]
            rows.add(STATE, i, Gam, Sw, Dx, Do, -g)
        for i in range(N):  # input rows u_i in U
            block = np.zeros((HU.shape[0], N * m))
            block[:, i * m : (i + 1) * m] = HU
            zeros = (np.zeros((HU.shape[0], nw)), np.zeros((HU.shape[0], n)), np.zeros((HU.shape[0], n_o)))
            rows.add(INPUT, i, block, *zeros, -hU)
        BN = self.Bbar[N * n :]
        Gam, Dx = Hf @ BN, Hf @ self.Abar[N * n :]
        rows.add(TERMINAL, N, Gam, np.zeros((Hf.shape[0], nw)), Dx, np.zeros((Hf.shape[0], n_o)), -hf)
        return rows

    def _set_policy(self, feedback: bool) -> None:
        """The free gain entries (``mask``, ``midx``), the sizes of ``theta``, ``Gam_t`` and which rows
        depend on ``w`` (``robust``) or not (``deterministic``)."""
        N, m, m_o = self.N, self.m, self.m_o
        # policy mask: M[t, l] free when the input u_t (block t) may react to v_l (block l < t)
        mask = np.zeros((N * m, N * m_o), dtype=bool)
        if feedback:
            for t in range(N):
                mask[t * m : (t + 1) * m, : t * m_o] = self.columns[: t * m_o]
        self.mask = mask
        self.midx = np.argwhere(mask)
        self.n_mu = N * m
        self.n_M = int(self.midx.shape[0])
        self.n_theta = self.n_mu + self.n_M
        # a_j(theta) = Sw_j + Dm[j] @ m   with   Dm[j][l, e] = Gam[j, t_e] if l == l_e
        G_t = self.Gam[:, self.midx[:, 0]] if self.n_M else np.zeros((self.n_rows, 0))
        #: ``Gam`` at the input index of every free gain entry: ``a_j = Sw_j + Dm_j m`` with
        #: ``Dm_j[l_e, e] = Gam_t[j, e]``.
        self.Gam_t = G_t
        # rows whose worst case does not depend on w (a_j == 0 for every policy): u_0 rows etc.
        dep = np.any(self.Sw != 0, axis=1)
        if self.n_M:
            dep |= np.any(G_t != 0, axis=1)
        self.robust = dep
        self.deterministic = ~dep

    def _set_cost(self) -> None:
        """The stacked cost weights (terminal weight ``P`` on ``x_N``) and the input Hessian ``Hu``."""
        N, n = self.N, self.n
        Qbar = np.kron(np.eye(N + 1), self.scenario.Q)
        Qbar[N * n :, N * n :] = self.P_f
        self.Qbar = Qbar
        self.Rbar = np.kron(np.eye(N), self.scenario.R)
        self.Hu = self.Bbar.T @ Qbar @ self.Bbar + self.Rbar  # J = u'Hu u + 2 u' Bbar'Q Abar x + ...
        #: the input applied before this solve, ``u_(-1)`` of the rate term (set by the controller)
        self.previous_input = np.zeros(self.m)
        #: ``(D, Rr_bar)`` of the rate term ``|D u - (u_(-1), 0, ...)|^2_Rr_bar`` (``None``: no rate term)
        self.rate: tuple[np.ndarray, np.ndarray] | None = None
        Rr = self.scenario.R_rate
        if np.any(Rr):
            m = self.m
            D = np.eye(N * m) - np.kron(np.eye(N, k=-1), np.eye(m))  # (D u)_i = u_i - u_(i-1), u_(-1) apart
            Rr_bar = np.kron(np.eye(N), Rr)
            self.rate = (D, Rr_bar)
            self.Hu = self.Hu + D.T @ Rr_bar @ D

    # ------------------------------------------------------------------ row data
    def d(self, x: np.ndarray, o: np.ndarray) -> np.ndarray:
        """Constant part ``d_j`` of every robust row at the current ``(x(k), o(k))``."""
        return self.Dx @ x + self.Do @ o + self.d0

    def labels(self, k: int) -> list[Hashable]:
        """Labels that identify a row across time steps (absolute time; terminal rows relative)."""
        out: list[Hashable] = []
        for r in self.info:
            if r.group == TERMINAL:
                out.append((TERMINAL, r.row))
            else:
                out.append((r.group, k + r.step, r.row))
        return out

    def split(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``theta -> (mu, M)``."""
        mu = np.asarray(theta[: self.n_mu], float)
        M = np.zeros(self.mask.shape)
        if self.n_M:
            M[self.mask] = theta[self.n_mu :]
        return mu, M

    def join(self, mu: np.ndarray, M: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(mu, float).ravel(), np.asarray(M, float)[self.mask]])

    def rows_at(self, theta: np.ndarray, x: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` with row ``j`` holding iff ``max_{w in W} A_j w <= b_j``."""
        mu, M = self.split(theta)
        A = self.Sw + self.Gam @ M
        b = -(self.d(x, o) + self.Gam @ mu)
        return A, b

    def gain_gradient(self, j: int, w: np.ndarray) -> np.ndarray:
        """Gradient of row ``j``'s value ``a_j(theta)' w`` with respect to the free gain entries, at ``w``.

        ``a_j = Sw_j + Gam_j M`` gives ``d/dM[t, l] = Gam[j, t] w[l]``; at a worst case ``w`` of the row
        over ``W_k`` this is a subgradient of the row's worst value (Danskin).
        """
        if not self.n_M:
            return np.zeros(0)
        return self.Gam_t[j] * np.asarray(w, float)[self.midx[:, 1]]

    # ------------------------------------------------------------------ cost
    def input_map(self, w: np.ndarray) -> np.ndarray:
        """``U(w)`` with ``u(w) = U(w) @ theta`` (shape ``(N m, n_theta)``)."""
        U = np.zeros((self.n_mu, self.n_theta))
        U[:, : self.n_mu] = np.eye(self.n_mu)
        if self.n_M:
            U[self.midx[:, 0], self.n_mu + np.arange(self.n_M)] = np.asarray(w)[self.midx[:, 1]]
        return U

    def cost(self, x: np.ndarray, w_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(H, f, c)`` with ``J(theta) = theta' H theta + 2 f' theta + c`` (eq. nomCost, and the rate
        term from :attr:`previous_input` when the scenario's cost has ``R_rate``)."""
        U = self.input_map(w_hat)
        ax = self.Abar @ x
        fu = self.Bbar.T @ self.Qbar @ ax
        H = U.T @ self.Hu @ U
        c = float(ax @ self.Qbar @ ax)
        if self.rate is not None:
            D, Rr_bar = self.rate
            u_prev = np.asarray(self.previous_input, float)
            fu = fu - D.T @ (Rr_bar[:, : self.m] @ u_prev)
            c += float(u_prev @ self.scenario.R_rate @ u_prev)
        return 0.5 * (H + H.T), U.T @ fu, c

    @staticmethod
    def cost_value(theta: np.ndarray, H: np.ndarray, f: np.ndarray, c: float) -> float:
        """``J(theta) = theta' H theta + 2 f' theta + c`` for ``(H, f, c)`` from :meth:`cost`."""
        return float(theta @ H @ theta + 2 * f @ theta + c)

    def nominal_trajectories(self, theta: np.ndarray, x: np.ndarray, o: np.ndarray, w_hat: np.ndarray):  # type: ignore[no-untyped-def]
        """Nominal ``(x_hat, u_hat, o_hat)`` as arrays of shape ``(N+1, n)``, ``(N, m)``, ``(N+1, n_o)``."""
        u = self.input_map(w_hat) @ theta
        xs = self.Abar @ x + self.Bbar @ u
        os_ = self.Tbar @ o + self.Sbar @ w_hat
        return xs.reshape(self.N + 1, self.n), u.reshape(self.N, self.m), os_.reshape(self.N + 1, self.n_o)

    @cached_property
    def S_pinv(self) -> np.ndarray:
        return np.linalg.pinv(self.scenario.S)

    def problem_size(self) -> dict[str, int]:
        """Size of the fully dualized OCP (every robust row against every row of W_0)."""
        W = self.scenario.admissible.build(0, self.scenario.o0)
        robust = int(np.count_nonzero(self.robust))
        return {
            "horizon": self.N,
            "policy_variables": self.n_theta,
            "robust_rows": robust,
            "deterministic_rows": int(np.count_nonzero(self.deterministic)),
            "admissible_rows": int(W.P.shape[0]),
            "multipliers": robust * int(W.P.shape[0]),
            "variables": self.n_theta + robust * int(W.P.shape[0]),
            "equalities": robust * int(W.P.shape[1]),
            "inequalities": self.n_rows + robust * int(W.P.shape[0]),
        }


def state_feedback_from_disturbance(
    structure: OCPStructure, mu: np.ndarray, M: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(mu, M) -> (c, K)`` with ``mu + M w = c + K o_stack(w)`` for every admissible trajectory.

    Uses ``v_l = S^+ (o_{l+1} - T o_l)`` (``S`` with full column rank): ``c = mu`` and ``K`` block
    lower triangular with blocks ``K_(t,j)`` for ``j <= t`` (eq. inputParam).  ``K`` has shape
    ``(N m, (N+1) n_o)``; its last block column is zero.
    """
    N, m, n_o, m_o = structure.N, structure.m, structure.n_o, structure.m_o
    Sp = structure.S_pinv
    T = structure.scenario.T
    K = np.zeros((N * m, (N + 1) * n_o))
    for t in range(N):
        for l in range(t):
            Mtl = M[t * m : (t + 1) * m, l * m_o : (l + 1) * m_o]
            K[t * m : (t + 1) * m, (l + 1) * n_o : (l + 2) * n_o] += Mtl @ Sp
            K[t * m : (t + 1) * m, l * n_o : (l + 1) * n_o] -= Mtl @ Sp @ T
    return np.asarray(mu, float).copy(), K


def disturbance_from_state_feedback(
    structure: OCPStructure, c: np.ndarray, K: np.ndarray, o: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(c, K) -> (mu, M)``: ``mu = c + K bold T o(k)``, ``M = K bold S``."""
    mu = np.asarray(c, float) + K @ (structure.Tbar @ np.asarray(o, float))
    M = K @ structure.Sbar
    return mu, M
