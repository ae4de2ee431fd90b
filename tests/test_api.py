"""Small contracts of the public API: settings are not shared, reprs stay short, bad
observations and actions name the field."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from dfmpc.agents.policy import DFMPCPolicy
from dfmpc.agents.shield import DFMPCShield
from dfmpc.controllers.dfmpc import DFMPC, DFMPCController
from dfmpc.core.errors import ValidationError
from dfmpc.ocp.rowgen import RowGenSettings

import dfmpc  # noqa: F401  (registers the environment)


def test_controllers_do_not_share_or_change_the_callers_settings(paper):
    settings = RowGenSettings()
    before = settings.qp
    a = DFMPC(paper, settings=settings, solver="PIQP")
    b = DFMPC(paper, settings=settings, solver="CLARABEL")
    assert settings.qp is before and settings.qp.solver == "PIQP"
    assert a.settings is not settings and a.settings.qp.solver == "PIQP" and b.settings.qp.solver == "CLARABEL"
    a.settings.backoff = 1e-3
    assert b.settings.backoff == settings.backoff != 1e-3


def test_reprs_are_one_line(paper):
    step = DFMPCController(paper).act(paper.x0, paper.o0, 0)
    for text in (repr(step), repr(step.solution)):
        assert "\n" not in text and len(text) < 400
    assert "status='optimal'" in repr(step.solution)


def test_policy_predict_names_a_bad_observation(paper):
    policy = DFMPCPolicy(paper)
    obs = np.concatenate([paper.x0, paper.o0, [0.0]])
    with pytest.raises(ValidationError, match="observation"):
        policy.predict(obs[:6])
    with pytest.raises(ValidationError, match="observation"):
        policy.predict(np.where(np.arange(obs.size) == 0, np.nan, obs))
    action, _ = policy.predict(obs)
    assert action.shape == (1,)


def test_shield_nan_action_is_a_validation_error():
    env = DFMPCShield(gym.make("dfmpc/Platoon-v0"))
    env.reset(seed=0)
    with pytest.raises(ValidationError, match="action"):
        env.step(np.array([np.nan], np.float32))
