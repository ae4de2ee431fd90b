"""``dfmpc reproduce`` on a reduced grid: the paper's claims and valid figures."""

from __future__ import annotations

import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    from dfmpc.experiments.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce")
    reproduce(out, grid=5, horizons=[4, 6, 8, 10, 12, 14], verbose=False)
    return out


def test_summary_values_recomputed(reproduced, paper):
    """summary.json against separate computations: X(5) of the environments A and B are disjoint by
    a scipy LP on their states at k = 5 (simulated here from the environments' inputs), the first
    input at k = 0 lies in the safe interval of the independent robust LP (tests/independent.py),
    and each closed loop ran the scenario's episode length."""
    from dfmpc.core.trajectories import paper_environment
    from independent import RobustLP
    from scipy.optimize import linprog

    s = json.loads((reproduced / "summary.json").read_text())
    o5 = {}
    for which in ("A", "B"):
        v = np.asarray(paper_environment(paper, which)).reshape(-1, paper.m_o)
        o = np.asarray(paper.o0, float)
        for t in range(5):
            o = paper.T @ o + paper.S @ v[t]
        o5[which] = o
    A_ub = np.vstack([paper.F, paper.F])
    b_ub = np.concatenate([paper.g - paper.G @ o5["A"], paper.g - paper.G @ o5["B"]])
    lp = linprog(np.zeros(paper.n_x), A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs")
    assert lp.status == 2  # infeasible: no ego state in both sets
    assert s["constraint_sets_k5_disjoint"] is True
    lo, hi = RobustLP(paper, paper.x0, paper.o0, 0).first_input_range()
    assert lo - 1e-6 <= float(s["u0_k0"]) <= hi + 1e-6, (lo, hi, s["u0_k0"])
    assert set(s["closed_loop"]) == {"A", "B"}
    assert all(run["steps"] == paper.config.episode_steps for run in s["closed_loop"].values())
    assert set(s["feasible_region_area"]) == {"dfmpc", "open_loop_rmpc", "multistage"}


def test_paper_claims_hold(reproduced):
    s = json.loads((reproduced / "summary.json").read_text())
    assert s["feasible_k0"] is True and s["open_loop_feasible_k0"] is False
    assert s["constraint_sets_k5_disjoint"] is True
    assert s["objective_k0"] == pytest.approx(10968.914, rel=1e-5)
    for run in s["closed_loop"].values():
        assert run["solved_every_step"] and run["candidate_feasible_every_step"]
        assert run["fallbacks"] == 0 and run["max_violation"] <= 1e-6 and run["final_state_norm"] <= 1e-2
    area = s["feasible_region_area"]
    assert area["dfmpc"] > area["open_loop_rmpc"]
    claims = json.loads((reproduced / "claims.json").read_text())
    assert claims["all_claims_hold"], [c for c in claims["claims"] if not c["holds"]]


def test_figures_are_valid_non_blank_pngs(reproduced):
    import matplotlib.image as mpimg

    s = json.loads((reproduced / "summary.json").read_text())
    assert len(s["figures"]) == 6
    for name in s["figures"]:
        path = reproduced / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
        assert float(np.std(img[..., :3])) > 0.02, f"{name} looks blank"
