"""Property tests (hypothesis) of the polytope and terminal-set utilities."""

from __future__ import annotations

import numpy as np
import pytest
from dfmpc.core.linear import dlqr, maximal_invariant_set, prediction_matrices, uncontrollable_modes
from dfmpc.core.polytope import Polytope
from dfmpc.core.prediction import least_distance_point
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def random_polytopes(draw, dim=None):
    d = draw(st.integers(2, 4)) if dim is None else dim
    n = draw(st.integers(d + 1, 10))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((n, d))
    center = rng.standard_normal(d)
    h = H @ center + rng.uniform(0.1, 2.0, n)  # centre strictly inside
    # add a bounding box so the set is bounded
    H = np.vstack([H, np.eye(d), -np.eye(d)])
    h = np.concatenate([h, center + 5, -(center - 5)])
    return Polytope(H, h), rng


@SETTINGS
@given(random_polytopes())
def test_support_matches_sampled_points(data):
    P, rng = data
    d = rng.standard_normal(P.dim)
    value = P.support(d)
    # an independent LP with scipy on the same data gives the same support value
    res = linprog(-d, A_ub=P.H, b_ub=P.h, bounds=(None, None), method="highs")
    assert abs(value - (-res.fun)) <= 1e-7 * (1 + abs(value))
    # no point of the set exceeds it
    lo, hi = P.bounding_box()
    pts = rng.uniform(lo, hi, size=(400, P.dim))
    inside = pts[np.all(pts @ P.H.T <= P.h, axis=1)]
    if inside.size:
        assert np.max(inside @ d) <= value + 1e-9


@SETTINGS
@given(random_polytopes())
def test_redundancy_removal_keeps_the_set(data):
    P, rng = data
    # duplicate and scale some rows: they are redundant by construction
    extra_H = np.vstack([P.H[:2] * 2.0, P.H[:1]])
    extra_h = np.concatenate([P.h[:2] * 2.0 + 1.0, P.h[:1] + 0.5])
    Q = Polytope(np.vstack([P.H, extra_H]), np.concatenate([P.h, extra_h]))
    R = Q.remove_redundant()
    assert R.n_rows <= P.n_rows
    lo, hi = Q.bounding_box()
    pts = rng.uniform(lo - 0.5, hi + 0.5, size=(500, P.dim))
    a = np.all(pts @ Q.H.T <= Q.h + 1e-9, axis=1)
    b = np.all(pts @ R.H.T <= R.h + 1e-9, axis=1)
    assert np.array_equal(a, b)
    # every kept row is a facet: removing it changes the set (some support value grows)
    for i in range(R.n_rows):
        others = Polytope(np.delete(R.H, i, 0), np.delete(R.h, i))
        assert others.support(R.H[i]) > R.h[i] + 1e-9


@SETTINGS
@given(random_polytopes())
def test_chebyshev_ball_is_inside(data):
    P, rng = data
    c, r = P.chebyshev()
    assert r > 0 and P.contains(c)
    dirs = rng.standard_normal((200, P.dim))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    assert np.all((c + r * dirs * (1 - 1e-9)) @ P.H.T <= P.h + 1e-9)
    # and it is the largest: every normalised row's slack at c is >= r, one of them equals r
    slack = (P.h - P.H @ c) / np.linalg.norm(P.H, axis=1)
    assert np.min(slack) == pytest.approx(r, rel=1e-6, abs=1e-9)


@SETTINGS
@given(random_polytopes())
def test_least_distance_point_is_the_projection_of_the_origin(data):
    P, rng = data
    w = least_distance_point(P.H, P.h)
    assert P.contains(w, tol=1e-8)
    # KKT of min ||w||^2: -w is in the cone of active normals -> no feasible point is closer
    pts = rng.uniform(*P.bounding_box(), size=(2000, P.dim))
    inside = pts[np.all(pts @ P.H.T <= P.h, axis=1)]
    if inside.size:
        assert np.min(np.linalg.norm(inside, axis=1)) >= np.linalg.norm(w) - 1e-7


def test_empty_and_unbounded_sets():
    E = Polytope(np.array([[1.0], [-1.0]]), np.array([0.0, -1.0]))  # x <= 0 and x >= 1
    assert E.is_empty()
    assert E.chebyshev()[1] == -np.inf
    U = Polytope(np.array([[1.0, 0.0]]), np.array([1.0]))
    assert not U.is_bounded()


@st.composite
def stable_systems(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(2, 3))
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, 1))
    return A, B, rng


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stable_systems())
def test_maximal_invariant_set_is_invariant_and_inside(data):
    A, B, rng = data
    if uncontrollable_modes(A, B):
        return
    n = A.shape[0]
    K, P = dlqr(A, B, np.eye(n), np.eye(1))
    AK = A + B @ K
    box = Polytope.from_box(-np.ones(n), np.ones(n))
    X = maximal_invariant_set(AK, box)
    # inside the constraint set and invariant: both as LP containment tests ...
    assert box.containment_excess(X) <= 1e-7
    assert X.preimage(AK).containment_excess(X) <= 1e-7
    # ... and on sampled points (independent of the LP code)
    pts = rng.uniform(-1, 1, size=(3000, n))
    inside = pts[np.all(pts @ X.H.T <= X.h + 1e-12, axis=1)]
    nxt = inside @ AK.T
    assert np.all(nxt @ X.H.T <= X.h + 1e-7)
    # maximality: a point outside X leaves the box within a few steps
    outside = pts[~np.all(pts @ X.H.T <= X.h + 1e-9, axis=1)][:50]
    for x in outside:
        y, left = x.copy(), False
        for _ in range(200):
            if not box.contains(y, tol=1e-9):
                left = True
                break
            y = AK @ y
        assert left


def test_lqr_satisfies_the_riccati_equation():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    K, P = dlqr(A, B, np.eye(2), np.eye(1))
    AK = A + B @ K
    # V_f(A_K x) - V_f(x) = -l(x, K x) for every x (Assumption 6 with equality)
    lhs = AK.T @ P @ AK - P
    rhs = -(np.eye(2) + K.T @ K)
    assert np.allclose(lhs, rhs, atol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(AK))) < 1


def test_prediction_matrices_follow_the_dynamics():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((3, 3))
    B = rng.standard_normal((3, 2))
    Abar, Bbar = prediction_matrices(A, B, 5)
    x = rng.standard_normal(3)
    u = rng.standard_normal(10)
    xs = (Abar @ x + Bbar @ u).reshape(6, 3)
    y = x
    for i in range(5):
        assert np.allclose(xs[i], y)
        y = A @ y + B @ u[2 * i : 2 * i + 2]
    assert np.allclose(xs[5], y)
