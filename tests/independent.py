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


def feasible_with_inputs(scenario, k: int, o_k, column: int, values) -> bool:  # type: ignore[no-untyped-def]
    """Whether the lifted admissible set at ``(k, o_k)`` holds a point whose environment input
    ``column`` (an event's, say) takes ``values`` over the horizon (one HiGHS feasibility LP)."""
    A_eq, b_eq, A_ub, b_ub, n_o, m_o, N = lifted_admissible_set(scenario, k, o_k)
    nz = A_eq.shape[1]
    fix = np.zeros((N, nz))
    for i in range(N):
        fix[i, N * n_o + i * m_o + column] = 1.0
    res = linprog(
        np.zeros(nz),
        A_ub=A_ub,
        b_ub=b_ub,
        A_eq=np.vstack([A_eq, fix]),
        b_eq=np.concatenate([b_eq, values]),
        bounds=(None, None),
        method="highs",
    )
    assert res.status in (0, 2), res.message
    return bool(res.status == 0)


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


# ----------------------------------------------------------------------------- the robust OCP, dualized here
class RobustLP:
    """The robust OCP's feasible set Pi_k for state-feedback policies (c, K), written independently:
    every row of :func:`policy_rows_state_form` (affine in the policy) is dualized against the lifted
    admissible set of :func:`lifted_admissible_set` (LP duality: max{a'z : A_ub z <= b_ub, A_eq z = b_eq}
    <= r  iff  some lam >= 0, nu have A_ub'lam + A_eq'nu = a and b_ub'lam + b_eq'nu <= r).

    Variables ``y = (p, lam_1, nu_1, lam_2, nu_2, ...)`` with ``p`` the free entries of (c, K) (K block
    lower triangular, blocks K_(t,l) for l <= t).  The affine maps are found by evaluating the rows
    at p = 0 and at every unit vector, so nothing of the library's structure is reused.
    """

    def __init__(self, scenario, x, o_k, k: int):  # type: ignore[no-untyped-def]
        import scipy.sparse as sp

        sc = scenario
        self.sc, self.x, self.o_k, self.k = sc, np.asarray(x, float), np.asarray(o_k, float), k
        N, m, n_o = sc.N, sc.m, sc.T.shape[0]
        self.N, self.m, self.n_o = N, m, n_o
        slots: list[tuple[str, int, int]] = [("c", i, 0) for i in range(N * m)]
        for t in range(N):
            for r in range(t * m, (t + 1) * m):
                slots += [("K", r, col) for col in range((t + 1) * n_o)]
        self.slots = slots
        n_p = len(slots)
        Xf = sc.terminal.X_f

        def rows_at(p: np.ndarray):  # type: ignore[no-untyped-def]
            c, K = self.policy(p)
            return policy_rows_state_form(sc, Xf.H, Xf.h, c, K, self.x, self.o_k)

        base = rows_at(np.zeros(n_p))
        coef0 = np.array([r[0] for r in base])
        const0 = np.array([r[1] for r in base])
        bound = np.array([r[2] for r in base])
        dcoef = np.zeros((n_p,) + coef0.shape)
        dconst = np.zeros((n_p, len(base)))
        for i in range(n_p):
            e = np.zeros(n_p)
            e[i] = 1.0
            rows = rows_at(e)
            dcoef[i] = np.array([r[0] for r in rows]) - coef0
            dconst[i] = np.array([r[1] for r in rows]) - const0
        Aeq, beq, Aub, bub, *_ = lifted_admissible_set(sc, k, self.o_k)
        n_ub, n_eq = Aub.shape[0], Aeq.shape[0]
        robust = [j for j in range(len(base)) if np.any(coef0[j] != 0) or np.any(dcoef[:, j] != 0)]
        n_mult = n_ub + n_eq
        n_y = n_p + len(robust) * n_mult
        E_rows, E_rhs, I_rows, I_rhs = [], [], [], []
        for j in range(len(base)):
            if j not in robust:  # deterministic row: const(p) <= bound
                I_rows.append(sp.hstack([sp.csr_matrix(dconst[:, j]), sp.csr_matrix((1, n_y - n_p))]))
                I_rhs.append(bound[j] - const0[j])
        for idx, j in enumerate(robust):
            off = n_p + idx * n_mult
            right = sp.csr_matrix((coef0.shape[1], n_y - off - n_mult))
            block = sp.hstack([sp.csr_matrix(Aub.T), sp.csr_matrix(Aeq.T)])
            eq = sp.hstack([sp.csr_matrix(-dcoef[:, j].T), sp.csr_matrix((coef0.shape[1], off - n_p)), block, right])
            E_rows.append(eq)
            E_rhs.append(coef0[j])
            ineq = np.zeros(n_y)
            ineq[:n_p] = dconst[:, j]
            ineq[off : off + n_mult] = np.concatenate([bub, beq])
            I_rows.append(sp.csr_matrix(ineq))
            I_rhs.append(bound[j] - const0[j])
        self.A_eq = sp.vstack(E_rows).tocsc()
        self.b_eq = np.concatenate(E_rhs)
        self.A_ub = sp.vstack(I_rows).tocsc()
        self.b_ub = np.asarray(I_rhs, float)
        self.bounds = [(None, None)] * n_p
        for _ in robust:
            self.bounds += [(0, None)] * n_ub + [(None, None)] * n_eq
        self.n_p, self.n_y = n_p, n_y
        self.nonneg = np.array([lo == 0 for lo, _ in self.bounds])

    def policy(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N, m, n_o = self.N, self.m, self.n_o
        c, K = np.zeros(N * m), np.zeros((N * m, (N + 1) * n_o))
        for val, (kind, r, col) in zip(p, self.slots):
            if kind == "c":
                c[r] = val
            else:
                K[r, col] = val
        return c, K

    def inputs_along(self, o_traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(L, l)`` with the inputs ``u = L p + l`` along ``o_traj = (o_0, ..., o_N)`` (here l = 0)."""
        o = np.asarray(o_traj, float).ravel()
        L = np.zeros((self.N * self.m, self.n_p))
        for i, (kind, r, col) in enumerate(self.slots):
            L[r, i] = 1.0 if kind == "c" else o[col]
        return L, np.zeros(self.N * self.m)

    def first_input_range(self) -> tuple[float, float]:
        """min and max of u_0 over Pi_k (a single input, m = 1), each by one HiGHS LP."""
        assert self.m == 1
        L, _ = self.inputs_along(np.vstack([self.o_k] * (self.N + 1)))  # u_0 reads o_0 = o(k) only
        obj = np.zeros(self.n_y)
        obj[: self.n_p] = L[0]
        out = []
        for sign in (1.0, -1.0):
            res = self.lp(sign * obj)
            assert res.status == 0, res.message
            out.append(sign * res.fun)
        return out[0], out[1]

    def lp(self, objective: np.ndarray, method: str = "highs", **options):  # type: ignore[no-untyped-def]
        """``min objective' y`` over the LP's feasible set (scipy's HiGHS, ``options`` to it)."""
        return linprog(
            objective,
            A_ub=self.A_ub,
            b_ub=self.b_ub,
            A_eq=self.A_eq,
            b_eq=self.b_eq,
            bounds=self.bounds,
            method=method,
            options=options or None,
        )

    def min_cost(self, o_nominal: np.ndarray):  # type: ignore[no-untyped-def]
        """min of the nominal cost (sum x'Qx + u'Ru over the horizon, x_N'Px_N with P from scipy's
        DARE) of the inputs along ``o_nominal`` over Pi_k, with cvxpy: (value, u along o_nominal, p)."""
        import cvxpy as cp

        sc = self.sc
        A, B, Q, R = (np.asarray(a, float) for a in (sc.A, sc.B, sc.Q, sc.R))
        P = terminal_cost_matrix(sc)
        L, _ = self.inputs_along(o_nominal)
        y = cp.Variable(self.n_y)
        u = L @ y[: self.n_p]
        xs = [self.x]
        cost = 0
        for t in range(self.N):
            ut = u[t * self.m : (t + 1) * self.m]
            cost += cp.quad_form(xs[-1], Q) + cp.quad_form(ut, R)
            xs.append(A @ xs[-1] + B @ ut)
        cost += cp.quad_form(xs[-1], P)
        cons = [self.A_eq @ y == self.b_eq, self.A_ub @ y <= self.b_ub, y[np.flatnonzero(self.nonneg)] >= 0]
        prob = cp.Problem(cp.Minimize(cost), cons)
        prob.solve(solver=cp.CLARABEL)
        assert prob.status == "optimal", prob.status
        p = np.asarray(y.value[: self.n_p])
        return float(prob.value), L @ p, p


def terminal_cost_matrix(scenario) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The LQR terminal weight: the discrete algebraic Riccati equation by scipy."""
    from scipy.linalg import solve_discrete_are

    return solve_discrete_are(np.asarray(scenario.A, float), np.asarray(scenario.B, float), scenario.Q, scenario.R)


def sequence_qp(scenario, x, o_k, w, branches=None):  # type: ignore[no-untyped-def]
    """An input sequence that satisfies every row along given environment inputs, with the least cost,
    by cvxpy on explicit x_i, u_i, o_i (eq. nomCost and the rows of Pi_k for K = 0).

    ``w`` is one input sequence (N, m_o); ``branches`` instead a list of (w_b, key_b) where key_b(t)
    names the decision variable of step t (equal keys: one shared input; the cost is the branches'
    mean).  Returns (value, {key: u}).
    """
    import cvxpy as cp

    sc = scenario
    A, B, F, G, g = (np.asarray(a, float) for a in (sc.A, sc.B, sc.F, sc.G, sc.g))
    Q, R, P = np.asarray(sc.Q, float), np.asarray(sc.R, float), terminal_cost_matrix(sc)
    T, S, N, m = np.asarray(sc.T, float), np.asarray(sc.S, float), sc.N, sc.m
    if branches is None:
        branches = [(np.asarray(w, float).reshape(N, -1), lambda t: t)]
    vars_: dict = {}
    cost = 0
    cons = []
    for wb, key in branches:
        wb = np.asarray(wb, float).reshape(N, -1)
        o = [np.asarray(o_k, float)]
        for t in range(N):
            o.append(T @ o[-1] + S @ wb[t])
        xs = [np.asarray(x, float)]
        for t in range(N):
            kt = key(t)
            if kt not in vars_:
                vars_[kt] = cp.Variable(m)
            u = vars_[kt]
            cons.append(sc.U.H @ u <= sc.U.h)
            cost += (cp.quad_form(xs[-1], Q) + cp.quad_form(u, R)) / len(branches)
            xs.append(A @ xs[-1] + B @ u)
            if t + 1 < N:
                cons.append(F @ xs[-1] + G @ o[t + 1] <= g)
        cost += cp.quad_form(xs[-1], P) / len(branches)
        cons.append(sc.terminal.X_f.H @ xs[-1] <= sc.terminal.X_f.h)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL)
    return (
        prob.status,
        (float(prob.value) if prob.status == "optimal" else np.nan),
        {kk: (None if v.value is None else np.asarray(v.value)) for kk, v in vars_.items()},
    )


def rows_along(scenario, x, o_k, w, u) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Every row of Pi_k for the input sequence u along the environment inputs w (K = 0 on one
    trajectory): row value minus bound, state rows at i = 1..N-1, input rows, terminal rows."""
    sc = scenario
    A, B, F, G, g = (np.asarray(a, float) for a in (sc.A, sc.B, sc.F, sc.G, sc.g))
    T, S, N, m = np.asarray(sc.T, float), np.asarray(sc.S, float), sc.N, sc.m
    w = np.asarray(w, float).reshape(N, -1)
    u = np.asarray(u, float).reshape(N, m)
    xs, o, out = np.asarray(x, float), np.asarray(o_k, float), []
    for t in range(N):
        out.append(sc.U.H @ u[t] - sc.U.h)
        xs, o = A @ xs + B @ u[t], T @ o + S @ w[t]
        if t + 1 < N:
            out.append(F @ xs + G @ o - g)
    out.append(sc.terminal.X_f.H @ xs - sc.terminal.X_f.h)
    return np.concatenate(out)


def sequence_cost(scenario, x, u) -> float:  # type: ignore[no-untyped-def]
    """The nominal cost of an input sequence from x (the DARE terminal weight)."""
    sc = scenario
    A, B, Q, R, P = np.asarray(sc.A, float), np.asarray(sc.B, float), sc.Q, sc.R, terminal_cost_matrix(sc)
    u = np.asarray(u, float).reshape(sc.N, sc.m)
    xs, J = np.asarray(x, float), 0.0
    for t in range(sc.N):
        J += float(xs @ Q @ xs + u[t] @ R @ u[t])
        xs = A @ xs + B @ u[t]
    return J + float(xs @ P @ xs)


# ----------------------------------------------------------------------------- the paper's assumptions, by LPs here
def _support(H, h, direction) -> float:  # type: ignore[no-untyped-def]
    """max direction' x over {x : H x <= h} by a scipy LP (inf when unbounded)."""
    res = linprog(-np.asarray(direction, float), A_ub=H, b_ub=h, bounds=(None, None), method="highs")
    if res.status == 3:
        return float("inf")
    assert res.status == 0, res.message
    return float(-res.fun)


def _excess(outer_H, outer_h, inner_H, inner_h) -> float:  # type: ignore[no-untyped-def]
    """How far {inner} leaves {outer}: max over outer's rows of (support of inner) - offset."""
    return max(_support(inner_H, inner_h, row) - b for row, b in zip(outer_H, outer_h))


def chebyshev_radius(scenario, k: int, o_k) -> float:  # type: ignore[no-untyped-def]
    """The radius of the largest ball in the admissible set of eq. (O_pred), in the coordinates of the
    environment inputs (v_0, ..., v_{N-1}): the states o_i are eliminated by the dynamics."""
    A, b = input_coordinates(scenario, k, o_k)
    norms = np.linalg.norm(A, axis=1)
    cost = np.zeros(A.shape[1] + 1)
    cost[-1] = -1.0
    res = linprog(
        cost,
        A_ub=np.hstack([A, norms[:, None]]),
        b_ub=b,
        bounds=[(None, None)] * A.shape[1] + [(0, None)],
        method="highs",
    )
    assert res.status in (0, 2), res.message
    return float(res.x[-1]) if res.status == 0 else float("-inf")


def input_coordinates(scenario, k: int, o_k):  # type: ignore[no-untyped-def]
    """The admissible set of eq. (O_pred) as ``{w : A w <= b}`` in the environment inputs
    ``w = (v_0, ..., v_{N-1})``, the states eliminated by the dynamics (rows without a coefficient dropped)."""
    _, _, Aub, bub, n_o, m_o, N = lifted_admissible_set(scenario, k, np.asarray(o_k, float))
    T, S = np.asarray(scenario.T, float), np.asarray(scenario.S, float)
    Phi, phi = np.zeros((N * n_o, N * m_o)), np.zeros(N * n_o)
    o = np.asarray(o_k, float)
    for i in range(1, N + 1):
        o = T @ o
        phi[(i - 1) * n_o : i * n_o] = o
        for j in range(i):
            Phi[(i - 1) * n_o : i * n_o, j * m_o : (j + 1) * m_o] = np.linalg.matrix_power(T, i - 1 - j) @ S
    A = Aub[:, : N * n_o] @ Phi + Aub[:, N * n_o :]
    b = bub - Aub[:, : N * n_o] @ phi
    keep = np.linalg.norm(A, axis=1) > 0
    assert np.all(b[~keep] >= 0)  # rows without a coefficient hold (0 <= b)
    return A[keep], b[keep]


def hull_radius(scenario, k: int, o_k) -> tuple[float, int]:  # type: ignore[no-untyped-def]
    """The radius of the largest ball of the admissible set within its affine hull, and the hull's
    dimension: a row is an implicit equality when its own LP finds no point with slack (min of
    ``b_r - A_r w`` over the set is 0), the hull is the null space of those rows (an SVD)."""
    A, b = input_coordinates(scenario, k, o_k)
    n = A.shape[1]
    # the largest slack of row r over the set: b_r - min A_r w = b_r + max (-A_r) w
    eq = np.array([b[r] + _support(A, b, -A[r]) <= 1e-9 for r in range(A.shape[0])])
    E = A[eq]
    w0 = np.linalg.lstsq(E, b[eq], rcond=None)[0] if E.size else np.zeros(n)
    _, sv, Vt = np.linalg.svd(E) if E.size else (None, np.zeros(0), np.eye(n))
    rank = int(np.sum(sv > 1e-9))
    Z = Vt[rank:].T
    Ah, bh = A[~eq] @ Z, b[~eq] - A[~eq] @ w0
    norms = np.linalg.norm(Ah, axis=1)
    res = linprog(
        np.r_[np.zeros(Z.shape[1]), -1.0],
        A_ub=np.hstack([Ah, norms[:, None]]),
        b_ub=bh,
        bounds=[(None, None)] * Z.shape[1] + [(0, None)],
        method="highs",
    )
    assert res.status == 0, res.message
    return float(res.x[-1]), int(Z.shape[1])


def assumption_numbers(scenario, k_max: int | None = None) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """The numbers behind Assumptions 2, 3, 6 and the ball of the paper, from the scenario's data:
    the LQR law from scipy's DARE (compared with the terminal law the scenario uses), X_f, the target
    region O_f, O(t), U and the admissible set at (0, o(0)); every containment is a scipy LP per row.

    ``kappa_error``: max |kappa - K_dare|; ``xf_bounded``: 1 when every coordinate is bounded on X_f;
    ``origin_margin``: min h of X_f; ``input_excess``: kappa X_f outside U; ``invariance_excess``:
    (A + B kappa) X_f outside X_f; ``spectral_radius`` of A + B kappa; ``row_excess``: the largest
    row of F x + G o - g over X_f x O_f; ``prediction_excess``: O(k + N) outside O_f for k < k_max
    (default 2 N); ``cost_decrease``: the largest eigenvalue of A_K'P A_K - P + Q + kappa'R kappa;
    ``radius``: the Chebyshev radius of the admissible set at k = 0."""
    A, B = np.asarray(scenario.A, float), np.asarray(scenario.B, float)
    Q, R = np.asarray(scenario.Q, float), np.asarray(scenario.R, float)
    P = terminal_cost_matrix(scenario)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    term = scenario.terminal
    kappa = np.asarray(term.kappa, float)
    Hf, hf = np.asarray(term.X_f.H, float), np.asarray(term.X_f.h, float)
    A_K = A + B @ kappa
    n = A.shape[0]
    box = [_support(Hf, hf, s * e) for e in np.eye(n) for s in (1.0, -1.0)]
    HU, hU = np.asarray(scenario.U.H, float), np.asarray(scenario.U.h, float)
    target = scenario.target_region
    Ht, ht = np.asarray(target.H, float), np.asarray(target.h, float)
    F, G, g = (np.asarray(a, float) for a in (scenario.F, scenario.G, scenario.g))
    rows = [
        (_support(Hf, hf, F[r]) if np.any(F[r]) else 0.0) + (_support(Ht, ht, G[r]) if np.any(G[r]) else 0.0) - g[r]
        for r in range(F.shape[0])
    ]
    N = scenario.N
    k_max = 2 * N if k_max is None else k_max
    pred = max(_excess(Ht, ht, scenario.O(k + N).H, scenario.O(k + N).h) for k in range(k_max))
    D = A_K.T @ P @ A_K - P + Q + kappa.T @ R @ kappa
    return {
        "kappa_error": float(np.max(np.abs(kappa - K))),
        "xf_bounded": float(all(np.isfinite(box))),
        "origin_margin": float(np.min(hf)),
        "input_excess": float(max(_support(Hf, hf, row @ kappa) - b for row, b in zip(HU, hU))),
        "invariance_excess": float(max(_support(Hf, hf, row @ A_K) - b for row, b in zip(Hf, hf))),
        "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(A_K)))),
        "row_excess": float(max(rows)),
        "prediction_excess": float(pred),
        "cost_decrease": float(np.max(np.linalg.eigvalsh(0.5 * (D + D.T)))),
        "radius": chebyshev_radius(scenario, 0, scenario.o0),
    }


def assumptions_hold(numbers: dict[str, float], tol: float = 1e-7) -> dict[str, bool]:
    """The verdicts of Assumptions 2, 3, 6 and the ball from :func:`assumption_numbers` (LP round-off
    ``tol``; the cost decrease is 0 in exact arithmetic for the LQR law, so only round-off is allowed)."""
    return {
        "2": bool(
            numbers["kappa_error"] <= 1e-6
            and numbers["xf_bounded"] == 1.0
            and numbers["origin_margin"] > 0
            and numbers["input_excess"] <= tol
            and numbers["invariance_excess"] <= tol
            and numbers["spectral_radius"] < 1
        ),
        "3": bool(numbers["row_excess"] <= tol and numbers["prediction_excess"] <= tol),
        "6": bool(numbers["cost_decrease"] <= 1e-8),
        "ball": bool(numbers["radius"] > 1e-6),
    }


def checked_shield_steps(env, scenario, steps: int, seed: int, tol: float = 1e-7):  # type: ignore[no-untyped-def]
    """``steps`` random proposals to a one-input shield ``env`` from ``reset(seed=seed)``, each step
    checked: the applied input starts the shield's plan and is the env's, nothing violates or falls
    back, and the plan keeps every row over ``W_k`` by the separate LPs of :func:`worst_case_rows`.
    Yields ``(x, o, k, info)`` with the state the step was taken from."""
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    for _ in range(steps):
        x, o, k = base.state
        _, _, _, _, info = env.step(rng.uniform(-1, 1, size=1).astype(np.float32))
        sh = info["shield"]
        mu, M = env.controller.plan
        assert np.allclose(mu[:1], sh["applied"]) and np.allclose(info["u"], sh["applied"])
        assert info["cost"] == 0.0 and not sh["fallback"]
        c, K = disturbance_to_state(scenario, np.asarray(mu, float), np.asarray(M, float))
        assert float(np.max(worst_case_rows(scenario, scenario.terminal.X_f, c, K, x, o, k))) <= tol
        yield x, o, k, info
