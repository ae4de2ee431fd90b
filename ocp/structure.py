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

from dataclasses import dataclass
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


class OCPStructure:
    """Constant matrices of the DFMPC OCP for one scenario and one policy class.

    Parameters
    ----------
    scenario:
        The problem data.
    feedback:
        ``True`` for the DFMPC policy (``M`` strictly lower triangular); ``False`` for one open-loop
        input sequence (``M = 0``, the robust MPC of the paper's references).
    """

    def __init__(self, scenario: Scenario, feedback: bool = True) -> None:
        self.scenario = scenario
        self.N = N = scenario.N
        self.n, self.m = scenario.n_x, scenario.m
        self.n_o, self.m_o = scenario.n_o, scenario.m_o
        self.feedback = feedback
        term = scenario.terminal
        self.kappa, self.P_f, self.X_f = term.kappa, term.P, term.X_f
        self.Abar, self.Bbar = prediction_matrices(scenario.A, scenario.B, N)
        self.Tbar, self.Sbar = environment_matrices(scenario.T, scenario.S, N)
        n, m, n_o, m_o = self.n, self.m, self.n_o, self.m_o
        F, G, g = scenario.F, scenario.G, scenario.g
        HU, hU = scenario.U.H, scenario.U.h
        Hf, hf = self.X_f.H, self.X_f.h
        nw = N * m_o
        Gam, Sw, Dx, Do, d0, info = [], [], [], [], [], []
        for i in range(1, N):  # state rows, steps 1..N-1 (step 0 is fixed data)
            Bi = self.Bbar[i * n : (i + 1) * n]
            Gam.append(F @ Bi)
            Sw.append(G @ self.Sbar[i * n_o : (i + 1) * n_o])
            Dx.append(F @ self.Abar[i * n : (i + 1) * n])
            Do.append(G @ self.Tbar[i * n_o : (i + 1) * n_o])
            d0.append(-g)
            info += [RowInfo(STATE, i, r) for r in range(F.shape[0])]
        for i in range(N):  # input rows u_i in U
            block = np.zeros((HU.shape[0], N * m))
            block[:, i * m : (i + 1) * m] = HU
            Gam.append(block)
            Sw.append(np.zeros((HU.shape[0], nw)))
            Dx.append(np.zeros((HU.shape[0], n)))
            Do.append(np.zeros((HU.shape[0], n_o)))
            d0.append(-hU)
            info += [RowInfo(INPUT, i, r) for r in range(HU.shape[0])]
        BN = self.Bbar[N * n :]
        Gam.append(Hf @ BN)
        Sw.append(np.zeros((Hf.shape[0], nw)))
        Dx.append(Hf @ self.Abar[N * n :])
        Do.append(np.zeros((Hf.shape[0], n_o)))
        d0.append(-hf)
        info += [RowInfo(TERMINAL, N, r) for r in range(Hf.shape[0])]
        self.Gam = np.vstack(Gam)
        self.Sw = np.vstack(Sw)
        self.Dx = np.vstack(Dx)
        self.Do = np.vstack(Do)
        self.d0 = np.concatenate(d0)
        self.info = info
        self.n_rows = self.Gam.shape[0]
        # policy mask: M[t, l] free when the input u_t (block t) may react to v_l (block l < t)
        mask = np.zeros((N * m, nw), dtype=bool)
        if feedback:
            for t in range(N):
                mask[t * m : (t + 1) * m, : t * m_o] = True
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
        for arr in (self.Gam, self.Sw, self.Dx, self.Do, self.d0, self.mask):
            arr.setflags(write=False)
        # cost: stacked weights, terminal weight P on x_N
        Qbar = np.kron(np.eye(N + 1), scenario.Q)
        Qbar[N * n :, N * n :] = self.P_f
        self.Qbar = Qbar
        self.Rbar = np.kron(np.eye(N), scenario.R)
        self.Hu = self.Bbar.T @ Qbar @ self.Bbar + self.Rbar  # J = u'Hu u + 2 u' Bbar'Q Abar x + ...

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
        """``(H, f, c)`` with ``J(theta) = theta' H theta + 2 f' theta + c`` (eq. nomCost)."""
        U = self.input_map(w_hat)
        ax = self.Abar @ x
        fu = self.Bbar.T @ self.Qbar @ ax
        H = U.T @ self.Hu @ U
        return 0.5 * (H + H.T), U.T @ fu, float(ax @ self.Qbar @ ax)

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
