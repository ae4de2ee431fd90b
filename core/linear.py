"""Linear-system utilities: prediction matrices, stabilizability, LQR and invariant sets.

Implements the stacked maps of eq. (xVec) of the paper, the terminal controller and cost
(Assumptions 2 and 6) through scipy's discrete algebraic Riccati equation, and the maximal
positively invariant set used as the terminal region X_f.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .errors import EmptySetError, ValidationError
from .polytope import Polytope, lp_max


def prediction_matrices(A: np.ndarray, B: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Stacked maps ``(bold A, bold B)`` of eq. (xVec): ``x_stack = bold A x + bold B u_stack``.

    ``x_stack = (x_0, ..., x_N)`` has ``(N+1) n`` entries and ``u_stack = (u_0, ..., u_{N-1})``
    has ``N m`` entries.  Row block ``i`` of ``bold B`` holds ``A^{i-1-j} B`` in column block ``j < i``.
    """
    n, m = B.shape
    powers = [np.eye(n)]
    for _ in range(N):
        powers.append(A @ powers[-1])
    Abar = np.vstack(powers)
    Bbar = np.zeros(((N + 1) * n, N * m))
    for i in range(1, N + 1):
        for j in range(i):
            Bbar[i * n : (i + 1) * n, j * m : (j + 1) * m] = powers[i - 1 - j] @ B
    return Abar, Bbar


def uncontrollable_modes(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> list[complex]:
    """Eigenvalues of ``A`` with ``|lambda| >= 1`` that fail the PBH rank test (not stabilizable)."""
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1 - 1e-12:
            continue
        M = np.hstack([A - lam * np.eye(n), B])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= tol * max(1.0, s[0]) or np.linalg.matrix_rank(M, tol=tol * max(1.0, s[0])) < n:
            bad.append(complex(lam))
    return bad


def check_stabilizable(A: np.ndarray, B: np.ndarray, field: str = "system") -> None:
    """Raise :class:`ValidationError` when ``(A, B)`` is not stabilizable (PBH test)."""
    bad = uncontrollable_modes(A, B)
    if bad:
        raise ValidationError(
            f"{field}.(A, B)",
            "a stabilizable pair (every eigenvalue with |lambda| >= 1 controllable)",
            [complex(round(b.real, 6), round(b.imag, 6)) for b in bad],
            "these modes fail the PBH rank test",
        )


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR: returns ``(kappa, P)`` with ``u = kappa x`` and ``V_f(x) = x' P x``.

    ``P`` solves the DARE (scipy); ``kappa = -(R + B'PB)^{-1} B'PA``.  With this pair
    ``V_f(A_K x) - V_f(x) = -l(x, kappa x)`` holds with equality (Assumption 6).
    """
    P = sla.solve_discrete_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    kappa = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return kappa, P


def maximal_invariant_set(A_cl: np.ndarray, constraint: Polytope, max_iter: int = 200, tol: float = 1e-9) -> Polytope:
    """Maximal positively invariant set of ``x+ = A_cl x`` inside ``constraint``.

    Standard recursion ``O_{t+1} = O_t ∩ {x : H A_cl^{t+1} x <= h}``, stopped as soon as every new
    half-space is redundant (LP test); the result has its redundant half-spaces removed.
    Raises :class:`ValidationError` when it does not converge (``A_cl`` not stable, or the
    constraint set unbounded).
    """
    H0, h0 = constraint.H, constraint.h
    H, h = H0.copy(), h0.copy()
    power = np.eye(A_cl.shape[0])
    for _ in range(max_iter):
        power = A_cl @ power
        Hn = H0 @ power
        redundant = True
        for Hi, hi in zip(Hn, h0):
            status, value, _ = lp_max(Hi, H, h)
            if status == "infeasible":
                raise EmptySetError(
                    "terminal.X_f",
                    "a non-empty invariant set",
                    "an empty set",
                    "no state stays in the terminal constraints under A + B kappa",
                )
            if status != "optimal" or value > hi + tol * max(1.0, abs(hi)):
                redundant = False
                break
        if redundant:
            return Polytope(H, h, name="X_f").remove_redundant()
        H = np.vstack([H, Hn])
        h = np.concatenate([h, h0])
    raise ValidationError(
        "terminal.X_f",
        f"a maximal invariant set found within {max_iter} iterations",
        "no convergence",
        "is A + B kappa Schur stable and the constraint set bounded?",
    )
