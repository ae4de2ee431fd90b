"""Layer 4 - the Gymnasium platoon environment and the human-driver models (paper, section 4).

Imports the set math (:mod:`dfmpc.core`) only, never the OCP or the controllers.  Rendering
(pygame, highway-env) and plotting (matplotlib) are imported when first used.
"""

from .drivers import Driver
from .platoon import CONSTRAINT_NAMES, REWARD_TERMS, PlatoonEnv, PlatoonEnvConfig
from .registry import DRIVERS, DriverSpec, make_driver
from .statistics import SafetyStatistics, SafetyTally
from .sumo import SumoDriver, SumoOptions, sumo_available

__all__ = [
    "CONSTRAINT_NAMES",
    "DRIVERS",
    "REWARD_TERMS",
    "Driver",
    "DriverSpec",
    "PlatoonEnv",
    "PlatoonEnvConfig",
    "SafetyStatistics",
    "SafetyTally",
    "SumoDriver",
    "SumoOptions",
    "make_driver",
    "sumo_available",
]
