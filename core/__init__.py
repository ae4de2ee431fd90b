"""Layer 1 - set math and problem data (numpy, scipy and PyYAML only; no cvxpy, no gymnasium).

Polytopes, prediction sets and admissible environment trajectories, LQR and terminal sets,
exact worst-case row evaluation and the checks of the paper's assumptions.
"""

from .errors import AssumptionError, ConfigError, DFMPCError, EmptySetError, ValidationError
from .polytope import Polytope
from .prediction import AbsoluteTimeSets, AdmissibleSet, AdmissibleSetBuilder, PredictionSets
from .scenario import Scenario, ScenarioConfig, builtin_scenarios, load_scenario

__all__ = [
    "AbsoluteTimeSets",
    "AdmissibleSet",
    "AdmissibleSetBuilder",
    "AssumptionError",
    "ConfigError",
    "DFMPCError",
    "EmptySetError",
    "Polytope",
    "PredictionSets",
    "Scenario",
    "ScenarioConfig",
    "ValidationError",
    "builtin_scenarios",
    "load_scenario",
]
