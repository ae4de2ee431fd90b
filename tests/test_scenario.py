"""Loading and validation of scenarios: every bad input names its field."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from dfmpc.core.checks import check_assumptions
from dfmpc.core.errors import ConfigError, EmptySetError, ValidationError
from dfmpc.core.scenario import builtin_scenarios, load_scenario, scenario_config
from toy import toy_config


def test_paper_scenario_matches_the_paper(paper):
    assert "paper" in builtin_scenarios()
    assert paper.N == 12 and paper.dt == 1.0 and paper.tau == 1.5
    assert np.allclose(paper.x0, [-60, 8]) and np.allclose(paper.o0, [-45.5, 8, -75.5, 8])
    # F, G, g exactly as in section 4
    tau = 1.5
    F = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, tau], [-1, -tau]])
    G = np.array([[-1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 0], [-1, -tau, 0, 0], [0, 0, 1, tau]])
    assert np.array_equal(paper.F, F) and np.array_equal(paper.G, G)
    assert np.array_equal(paper.g, [-6, -6, 12, 0.05, -5, -5])
    assert np.allclose(paper.A, [[1, 1], [0, 1]]) and np.allclose(paper.B, [[0.5], [1]])
    assert paper.U.contains([4.0]) and paper.U.contains([-6.0]) and not paper.U.contains([4.1])
    assert paper.V.contains([1.0, -2.0]) and not paper.V.contains([1.1, 0.0])


def test_terminal_set_matches_scenario_md(paper):
    lo, hi = paper.terminal.X_f.bounding_box()
    assert lo == pytest.approx([-4.0, -0.05], abs=1e-6)
    assert hi[0] == pytest.approx(0.118, abs=2e-3) and hi[1] == pytest.approx(2.0, abs=1e-6)


def test_assumptions_hold_for_the_paper_scenario(paper):
    """The report's verdicts against the assumptions recomputed from the scenario's data with scipy
    LPs (tests/independent.py): the LQR law from the DARE, kappa X_f in U, the invariance of X_f, the
    rows on X_f x O_f, O(k + N) in O_f, the cost decrease and the ball in the admissible set.
    Assumption 1 holds by construction for O_(i|k) = O(k + i), the sets of eq. (O_pred)."""
    from independent import assumption_numbers, assumptions_hold

    report = check_assumptions(paper)
    numbers = assumption_numbers(paper)
    held = assumptions_hold(numbers)
    verdicts = {r.name.split(" (")[0]: r.holds for r in report.reports}
    assert verdicts == {
        "Assumption 1": True,
        "Assumption 2": held["2"],
        "Assumption 3": held["3"],
        "Assumption 6": held["6"],
        "Assumption 7": held["ball"],
    }
    assert all(held.values()) and report.holds, report.format()
    # the margins are real ones, not round-off: the LQR law keeps U with room, X_f has the origin inside
    assert numbers["input_excess"] < -1.0 and numbers["origin_margin"] >= 0.05 and numbers["spectral_radius"] < 0.5
    ball = {r.name: r.numbers for r in report.reports}["Assumption 7 (ball in the admissible set)"]["min_radius"]
    assert ball == pytest.approx(numbers["radius"], rel=1e-6) and numbers["radius"] > 0.01


def test_a_scenario_that_violates_assumption_3_is_reported():
    # the target region starts two steps after the horizon: O_(N|0) is the driving set, not O_f
    sc = load_scenario("paper", **{"platoon.target_time": 14})
    report = check_assumptions(sc)
    failed = [r.name for r in report.failed()]
    assert failed == ["Assumption 3 (target region)"]
    a3 = next(r for r in report.reports if "Assumption 3" in r.name)
    assert a3.numbers["prediction_excess"] > 1.0  # by how much: metres of position outside O_f


def test_a_target_that_leaves_no_terminal_set_fails_assumption_2():
    sc = load_scenario("paper", **{"platoon.target.follower_position_max": -2.0})
    report = check_assumptions(sc)
    assert not report.holds
    assert "Assumption 2 (terminal region)" in [r.name for r in report.failed()]


def test_strict_construction_raises():
    from dfmpc.core.checks import require_assumptions
    from dfmpc.core.errors import AssumptionError

    with pytest.raises(AssumptionError, match="Assumption 3"):
        require_assumptions(load_scenario("paper", **{"platoon.target_time": 14}))


def test_unknown_key_is_named(tmp_path):
    data = yaml.safe_load(open(_paper_path()))
    data["platoon"]["tua"] = 1.5
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"platoon\.tua"):
        load_scenario(p)


def test_wrong_type_is_named():
    with pytest.raises(ConfigError, match=r"horizon: expected an integer"):
        load_scenario("paper", horizon="twelve")
    with pytest.raises(ConfigError, match=r"platoon\.tau: expected a number"):
        load_scenario("paper", **{"platoon.tau": "fast"})


def test_horizon_out_of_range():
    with pytest.raises(ValidationError, match=r"^horizon: expected an integer in \[2, 60\]"):
        load_scenario("paper", horizon=1)


def test_initial_state_outside_constraints():
    with pytest.raises(ValidationError, match=r"^initial\.x"):
        load_scenario("paper", **{"initial.x": (-40.0, 8.0)})
    with pytest.raises(ValidationError, match=r"^initial\.o"):
        load_scenario("paper", **{"initial.o": (-45.5, 13.0, -75.5, 8.0)})


def test_empty_sets_are_named():
    with pytest.raises(EmptySetError, match=r"platoon\.accel"):
        load_scenario("paper", **{"platoon.accel": (2.0, -1.0)})
    with pytest.raises(EmptySetError, match=r"prediction\.state_sets"):
        load_scenario("paper", **{"platoon.driving.speed": (5.0, 1.0)})


_linear_config = toy_config


def test_linear_scenarios_validate_shapes_nan_and_stabilizability():
    sc = load_scenario(_linear_config())
    assert sc.n_x == 2 and sc.n_o == 1
    with pytest.raises(ValidationError, match=r"^linear\.B: expected shape \(2, any\)"):
        load_scenario(_linear_config(**{"linear.B": [[0.5], [1.0], [2.0]]}))
    with pytest.raises(ValidationError, match=r"^linear\.A: expected finite values"):
        load_scenario(_linear_config(**{"linear.A": [[1.0, float("nan")], [0.0, 1.0]]}))
    with pytest.raises(ValidationError, match=r"^linear\.G"):
        load_scenario(_linear_config(**{"linear.G": [[-1.0, 2.0]]}))
    with pytest.raises(ValidationError, match=r"stabilizable"):
        load_scenario(_linear_config(**{"linear.A": [[1.0, 0.0], [0.0, 1.2]], "linear.B": [[1.0], [0.0]]}))
    with pytest.raises(EmptySetError, match=r"environment_input_set"):
        load_scenario(_linear_config(**{"linear.environment_input_set": {"H": [[1.0], [-1.0]], "h": [-1.0, 0.0]}}))


def test_configs_ship_as_package_data():
    from importlib import resources

    files = [p.name for p in resources.files("dfmpc.configs").joinpath("scenarios").iterdir()]
    assert "paper.yaml" in files
    cfg = scenario_config("paper")
    assert cfg.name == "paper"


def _paper_path():
    from importlib import resources

    return str(resources.files("dfmpc.configs").joinpath("scenarios", "paper.yaml"))
