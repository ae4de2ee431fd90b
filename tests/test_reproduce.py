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


def test_summary_has_exactly_the_issue_keys(reproduced):
    summary = json.loads((reproduced / "summary.json").read_text())
    assert set(summary) == {
        "feasible_k0",
        "open_loop_feasible_k0",
        "objective_k0",
        "u0_k0",
        "constraint_sets_k5_disjoint",
        "closed_loop",
        "feasible_region_area",
        "figures",
    }
    assert set(summary["closed_loop"]) == {"A", "B"}
    for run in summary["closed_loop"].values():
        assert set(run) == {
            "steps",
            "solved_every_step",
            "candidate_feasible_every_step",
            "fallbacks",
            "max_violation",
            "final_state_norm",
        }
    assert set(summary["feasible_region_area"]) == {"dfmpc", "open_loop_rmpc", "multistage"}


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
