"""swarm_env: a PettingZoo environment of Lee & Chong's adaptive flocking of robot swarms.

Importing this package imports neither torch nor stable-baselines3.
"""

from swarm_env.params import FlockingParams, ObservationLayout, RewardWeights
from swarm_env.scenarios import SCENARIOS, Scenario, get_scenario

__version__ = "0.1.0"

__all__ = [
    "SCENARIOS",
    "FlockingParams",
    "ObservationLayout",
    "RewardWeights",
    "Scenario",
    "__version__",
    "get_scenario",
]
