"""Independent re-implementations used by the tests to check the library's mathematics.

Nothing here imports dfmpc.core.prediction, dfmpc.ocp or dfmpc.controllers: the admissible set is
written in the *lifted* coordinates (o_1..o_N, v_0..v_{N-1}) straight from eq. (O_pred), with the
dynamics as equality constraints, and every robust row is maximised with its own scipy LP.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog


def lifted_admissible_set(scenario, k: int, o_k: np.ndarray):  # type: ignore[no-untyped-def]
    """Eq. (O_pred) in lifted variables z = (o_1, ..., o_N, v_0, ..., v_{N-1}).

    Returns (A_eq, b_eq, A_ub, b_ub, n_o, m_o, N) with o_0 = o(k) substituted.
    """
    T, S, N = np.asarray(scenario.T), np.asarray(scenario.S), scenario.N
    n_o, m_o = S.shape
    nz = N * n_o + N * m_o
    oi = lambda i: slice((i - 1) * n_o, i * n_o)  # o_i, i >= 1  # noqa: E731
    vi = lambda i: slice(N * n_o + i * m_o, N * n_o + (i + 1) * m_o)  # v_i  # noqa: E731
    Aeq, beq = [], []
    for i in range(1, N + 1):  # o_i - T o_{i-1} - S v_{i-1} = 0
        rows = np.zeros((n_o, nz))
        rows[:, oi(i)] = np.eye(n_o)
        rows[:, vi(i - 1)] = -S
        if i >= 2:
            rows[:, oi(i - 1)] = -T
            rhs = np.zeros(n_o)
        else:
            rhs = T @ o_k
        Aeq.append(rows)
        beq.append(rhs)
    Aub, bub = [], []
    V = scenario.V
    for i in range(N):
        rows = np.zeros((V.H.shape[0], nz))
        rows[:, vi(i)] = V.H
        Aub.append(rows)
        bub.append(V.h)
    for i in range(1, N + 1):
        O = scenario.O(k + i)
        rows = np.zeros((O.H.shape[0], nz))
        rows[:, oi(i)] = O.H
        Aub.append(rows)
        bub.append(O.h)
    return np.vstack(Aeq), np.concatenate(beq), np.vstack(Aub), np.concatenate(bub), n_o, m_o, N


def policy_rows_state_form(scenario, X_f_H, X_f_h, c, K, x, o_k):  # type: ignore[no-untyped-def]
    """Every constraint row of Pi_k for the state-feedback policy u_i = c_i + sum_l K_(i,l) o_l,
    as (coefficients on the lifted z, constant, bound): row holds iff coef @ z + const <= bound."""
    A, B, F, G, g = (np.asarray(a) for a in (scenario.A, scenario.B, scenario.F, scenario.G, scenario.g))
    N = scenario.N
    n, m = B.shape
    n_o = scenario.T.shape[0]
    m_o = scenario.S.shape[1]
    nz = N * n_o + N * m_o

    # u_t as affine function of z: u_t = cu[t] + Cu[t] @ z  (o_0 = o_k known)
    cu, Cu = [], []
    for t in range(N):
        const = c[t * m : (t + 1) * m] + K[t * m : (t + 1) * m, 0:n_o] @ o_k
        coef = np.zeros((m, nz))
        for l in range(1, t + 1):
            coef[:, (l - 1) * n_o : l * n_o] += K[t * m : (t + 1) * m, l * n_o : (l + 1) * n_o]
        cu.append(const)
        Cu.append(coef)
    # x_i affine in z
    cx, Cx = [np.asarray(x, float)], [np.zeros((n, nz))]
    for i in range(N):
        cx.append(A @ cx[-1] + B @ cu[i])
        Cx.append(A @ Cx[-1] + B @ Cu[i])
    rows = []
    for i in range(1, N):
        for r in range(F.shape[0]):
            coef = F[r] @ Cx[i] + G[r] @ _o_coef(i, n_o, nz)
            const = F[r] @ cx[i]
            rows.append((coef, const, g[r]))
    HU, hU = scenario.U.H, scenario.U.h
    for i in range(N):
        for r in range(HU.shape[0]):
            rows.append((HU[r] @ Cu[i], HU[r] @ cu[i], hU[r]))
    for r in range(X_f_H.shape[0]):
        rows.append((X_f_H[r] @ Cx[N], X_f_H[r] @ cx[N], X_f_h[r]))
    return rows


def _o_coef(i: int, n_o: int, nz: int) -> np.ndarray:
    C = np.zeros((n_o, nz))
    C[:, (i - 1) * n_o : i * n_o] = np.eye(n_o)
    return C


def worst_case_rows(scenario, X_f, c, K, x, o_k, k):  # type: ignore[no-untyped-def]
    """max over the lifted admissible set of every row minus its bound (one LP per row)."""
    Aeq, beq, Aub, bub, *_ = lifted_admissible_set(scenario, k, np.asarray(o_k, float))
    out = []
    for coef, const, bound in policy_rows_state_form(scenario, X_f.H, X_f.h, c, K, x, o_k):
        if not np.any(np.abs(coef) > 0):
            out.append(const - bound)
            continue
        res = linprog(-coef, A_ub=Aub, b_ub=bub, A_eq=Aeq, b_eq=beq, bounds=(None, None), method="highs")
        assert res.status == 0, res.message
        out.append(-res.fun + const - bound)
    return np.asarray(out)


def disturbance_to_state(scenario, mu, M):  # type: ignore[no-untyped-def]
    """(mu, M) -> (c, K) with v_l = S^+ (o_{l+1} - T o_l), written independently."""
    N, m = scenario.N, scenario.m
    n_o, m_o = scenario.T.shape[0], scenario.S.shape[1]
    Sp = np.linalg.pinv(scenario.S)
    K = np.zeros((N * m, (N + 1) * n_o))
    for t in range(N):
        for l in range(t):
            Mtl = M[t * m : (t + 1) * m, l * m_o : (l + 1) * m_o]
            K[t * m : (t + 1) * m, (l + 1) * n_o : (l + 2) * n_o] += Mtl @ Sp
            K[t * m : (t + 1) * m, l * n_o : (l + 1) * n_o] -= Mtl @ Sp @ scenario.T
    return np.asarray(mu, float), K


def random_admissible_lifted(scenario, k, o_k, rng):  # type: ignore[no-untyped-def]
    """A random admissible (o_1..o_N, v_0..v_{N-1}) from an LP in a random direction, mixed with
    the Chebyshev-free centre of two other LP extremes (a point of the set, not always a vertex)."""
    Aeq, beq, Aub, bub, n_o, m_o, N = lifted_admissible_set(scenario, k, np.asarray(o_k, float))
    pts = []
    for _ in range(3):
        d = rng.standard_normal(Aub.shape[1])
        res = linprog(-d, A_ub=Aub, b_ub=bub, A_eq=Aeq, b_eq=beq, bounds=(None, None), method="highs")
        assert res.status == 0
        pts.append(res.x)
    wts = rng.dirichlet(np.ones(3))
    z = sum(w * p for w, p in zip(wts, pts))
    o = np.vstack([o_k, z[: N * n_o].reshape(N, n_o)])
    v = z[N * n_o :].reshape(N, m_o)
    return o, v
