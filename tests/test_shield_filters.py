"""The shields compared with the DFMPC's (``+shield:filter=nominal|cbf``, ``+shield:action=replace``),
each checked by a separate computation:

* the CBF filter: its one-step barrier condition holds for every vertex of ``V`` (vertices enumerated
  here, the next states simulated here), and its input is the projection onto the interval those
  conditions leave;
* the nominal filter: its plan keeps every row along the nominal environment trajectory (rows written
  independently, tests/independent.py), and no first input closer to the proposal does (a separate
  LP over the rest of the sequence);
* the DFMPC filter with replacement: every replaced step applies the DFMPC's own input, its policy
  keeps every robust row over the admissible set (separate LPs), and no constraint is violated.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.shield import CBFShield, DFMPCShield, NominalShield
from dfmpc.agents.specs import parse_controller, shield_env
from dfmpc.controllers.cbf import RobustCBFFilter
from dfmpc.controllers.filter import SafetyFilter
from dfmpc.core.errors import ValidationError
from independent import policy_rows_state_form
from scipy.optimize import linprog

import dfmpc  # noqa: F401  (registers the environment)

ROW_TOL = 1e-7


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("DFMPC_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "dfmpc-cache"))


def _box_vertices(scenario) -> np.ndarray:
    """The vertices of V, a box here: every combination of its per-axis bounds (by LP)."""
    H, h = scenario.V.H, scenario.V.h
    bounds = []
    for i in range(H.shape[1]):
        e = np.zeros(H.shape[1])
        e[i] = 1.0
        hi = -linprog(-e, A_ub=H, b_ub=h, bounds=(None, None), method="highs").fun
        lo = linprog(e, A_ub=H, b_ub=h, bounds=(None, None), method="highs").fun
        bounds.append((lo, hi))
    return np.array(list(itertools.product(*bounds)))


def _states(driver: str, seed: int, steps: int):
    """States visited by random inputs from random starts (``(x, o, k)``)."""
    env = gym.make("dfmpc/Platoon-v0", driver=driver, randomize_initial_state=True)
    rng = np.random.default_rng(seed)
    out = []
    ep = 0
    while len(out) < steps:
        env.reset(seed=seed + ep)
        ep += 1
        done = False
        while not done and len(out) < steps:
            out.append(tuple(np.array(a) if not isinstance(a, int) else a for a in env.unwrapped.state))
            _, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, size=1).astype(np.float32))
            done = term or trunc
    return out


# ----------------------------------------------------------------------------------- the CBF filter
def test_cbf_condition_holds_for_every_vertex_of_V_and_the_input_is_the_projection(paper):
    """At 40 visited states and random proposals: with status optimal, h_j(x+, o+) >= (1 - gamma)
    h_j(x, o) for every vertex of V (next states simulated here), the input is in U, and it equals
    clip(a, lo, hi) of the interval those conditions leave (computed here)."""
    gamma = 0.5
    filt = RobustCBFFilter(paper, gamma=gamma)
    vertices = _box_vertices(paper)
    assert len(vertices) == 4
    rng = np.random.default_rng(5)
    A, B, T, S, F, G, g = paper.A, paper.B, paper.T, paper.S, paper.F, paper.G, paper.g
    solved = relaxed = clipped = 0
    for x, o, k in _states("uniform", 300, 40):
        a = rng.uniform(-6.0, 4.0, size=1)
        res = filt.act(x, o, k, proposal=a)
        u = res.u
        h_now = g - F @ x - G @ o
        # the interval of inputs that keep every condition for every vertex, from the rows directly
        lo, hi = -6.0, 4.0
        for v in vertices:
            base = g - F @ (A @ x) - G @ (T @ o + S @ v) - (1 - gamma) * h_now  # condition: (F B) u <= base
            for fb, b in zip((F @ B)[:, 0], base):
                if fb > 1e-12:
                    hi = min(hi, b / fb)
                elif fb < -1e-12:
                    lo = max(lo, b / fb)
                else:
                    lo = lo if b >= 0 else np.inf
        if res.status == "optimal":
            solved += 1
            assert not res.fallback
            assert lo <= hi + 1e-9
            for v in vertices:
                h_next = g - F @ (A @ x + B @ u) - G @ (T @ o + S @ v)
                assert np.all(h_next >= (1 - gamma) * h_now - 1e-6), (k, v, h_next - (1 - gamma) * h_now)
            assert -6.0 - 1e-9 <= u[0] <= 4.0 + 1e-9
            assert u[0] == pytest.approx(np.clip(a[0], lo, hi), abs=1e-5)
            clipped += int(abs(u[0] - a[0]) > 1e-6)
        else:
            relaxed += 1
            assert res.fallback and res.fallback_kind == "cbf-slack" and lo > hi - 1e-9
    assert solved >= 10 and clipped >= 1, (solved, relaxed, clipped)


def test_cbf_gamma_is_validated(paper):
    for bad in (0.0, 1.5, "0.5", True):
        with pytest.raises(ValidationError, match="gamma"):
            RobustCBFFilter(paper, gamma=bad)


# ------------------------------------------------------------------------------- the nominal filter
def _nominal_rows(paper, x, o, k, w_hat):
    """Rows of an input sequence c along the environment trajectory of w_hat: (R, r0) with rows
    R c + r0 <= 0 (tests/independent.py's rows, evaluated at the lifted point of w_hat)."""
    N, m, n_o, m_o = paper.N, paper.m, paper.n_o, paper.m_o
    traj, prev = [], np.asarray(o, float)
    for i in range(N):
        prev = paper.T @ prev + paper.S @ w_hat[i * m_o : (i + 1) * m_o]
        traj.append(prev)
    z = np.concatenate([*traj, w_hat])
    K = np.zeros((N * m, (N + 1) * n_o))
    X_f = paper.terminal.X_f

    def values(c):
        return np.array(
            [coef @ z + const - bound for coef, const, bound in policy_rows_state_form(paper, X_f.H, X_f.h, c, K, x, o)]
        )

    r0 = values(np.zeros(N * m))
    R = np.column_stack([values(e) - r0 for e in np.eye(N * m)])
    return R, r0


def test_nominal_filter_follows_the_nominal_prediction_and_projects(paper):
    """At 24 visited states: the plan keeps every row along the nominal trajectory (rows written
    independently), its first input is the proposal's projection (a first input 1e-3 closer to the
    proposal has no feasible rest, by LP), and a proposal inside passes unchanged."""
    env = NominalShield(gym.make("dfmpc/Platoon-v0", driver="uniform", randomize_initial_state=True))
    ctrl = env.controller
    rng = np.random.default_rng(8)
    moved = 0
    for x, o, k in _states("uniform", 400, 24):
        ctrl.reset()
        a = rng.choice([-6.0, 4.0], size=1) * rng.uniform(0.5, 1.0)  # mostly beyond what is safe
        res = ctrl.act(x, o, k, proposal=a)
        if not res.solution.feasible:
            continue
        sol = res.solution
        w_hat = sol.w_hat
        W = paper.admissible.build(k, o)
        assert np.all(W.P @ w_hat <= W.q + 1e-7)  # the nominal trajectory is admissible
        R, r0 = _nominal_rows(paper, x, o, k, w_hat)
        assert np.max(R @ sol.mu + r0) <= 1e-7
        assert res.u[0] == sol.mu[0]
        if abs(res.u[0] - a[0]) > 1e-4:
            moved += 1
            closer = res.u[0] + 1e-3 * np.sign(a[0] - res.u[0])
            bounds = [(closer, closer)] + [(None, None)] * (paper.N * paper.m - 1)
            lp = linprog(np.zeros(paper.N * paper.m), A_ub=R, b_ub=-r0, bounds=bounds, method="highs")
            assert lp.status == 2, (k, a, res.u, closer)  # infeasible
        else:
            # a proposal the filter passes: a plan starting with it keeps every nominal row
            bounds = [(a[0], a[0])] + [(None, None)] * (paper.N * paper.m - 1)
            lp = linprog(np.zeros(paper.N * paper.m), A_ub=R, b_ub=-r0 + 1e-6, bounds=bounds, method="highs")
            assert lp.status == 0
    assert moved >= 2


@pytest.mark.slow
def test_nominal_filter_is_not_robust_where_the_dfmpc_filter_is(paper):
    """The nominal trajectory is one of the admissible ones, so the robust filter's safe inputs lie
    inside the nominal filter's: for full acceleration and full braking the exact robust filter
    never allows more, and at some visited states strictly less."""
    nominal = NominalShield(gym.make("dfmpc/Platoon-v0", driver="uniform")).controller
    robust = SafetyFilter(paper, mode="exact", first_step=())
    stricter = 0
    for x, o, k in _states("uniform", 500, 5):
        for a in (4.0, -6.0):
            nominal.reset()
            robust.reset()
            u_nom = nominal.act(x, o, k, proposal=[a]).u[0]
            u_rob = robust.act(x, o, k, proposal=[a]).u[0]
            sign = 1.0 if a > 0 else -1.0
            assert sign * (u_rob - u_nom) <= 1e-5, (k, a, u_nom, u_rob)
            stricter += int(sign * (u_nom - u_rob) > 1e-3)
    assert stricter >= 2


# the DFMPC filter's replacement (action="replace") is tested in test_safety_path.py


# ------------------------------------------------------------------------------------ the interface
@pytest.mark.parametrize(
    "text,cls,mode,action",
    [
        ("random+shield", DFMPCShield, "certified", "project"),
        ("random+shield:filter=nominal", NominalShield, "-", "project"),
        ("random+shield:filter=cbf", CBFShield, "-", "project"),
        ("random+shield:mode=exact:action=replace", DFMPCShield, "exact", "replace"),
    ],
)
def test_specs_build_the_shields_with_the_same_info_keys(text, cls, mode, action):
    spec = parse_controller(text)
    env = shield_env(spec, gym.make("dfmpc/Platoon-v0", driver="adversarial", episode_steps=3))
    assert type(env) is cls and env.mode == mode and env.action == action
    env.reset(seed=1)
    keys = None
    for _ in range(3):
        _, _, term, trunc, info = env.step(np.array([1.0], dtype=np.float32))
        sh = info["shield"]
        keys = set(sh) if keys is None else keys
        assert set(sh) == keys
        assert sh["correction"] == pytest.approx(abs(sh["applied"][0] - sh["proposed"][0]))
    reference = DFMPCShield(gym.make("dfmpc/Platoon-v0", episode_steps=3))
    reference.reset(seed=1)
    assert keys == set(reference.step(np.array([1.0], dtype=np.float32))[4]["shield"])
    assert "shield_episode" in info and info["shield_episode"]["steps"] == 3


@pytest.mark.parametrize(
    "text", ["random+shield:filter=pid", "random+shield:filter=cbf:mode=exact", "random+shield:action=mask"]
)
def test_bad_shield_options_name_the_field(text):
    with pytest.raises(ValidationError, match="--controllers"):
        parse_controller(text)
