"""Reference policies for ``swarm_env``: the paper's rule controller (``LeeChongPolicy``)
and the classical comparators (``OlfatiSaberPolicy``, ``ReynoldsPolicy``,
``GoToGoalPolicy``: ``baselines.comparators``, docs/comparators.md).

Policies here act from the environment's observations alone, exactly as a learned policy
does, so they can be scored by the same evaluation harness. Every policy of the project
derives from ``BatchPolicy`` (``baselines.base``): it writes ``act`` on an (N, obs_dim)
batch, and the base gives it the PettingZoo dict form, the norm cap and ``seed``.
"""

from baselines.base import BatchPolicy
from baselines.comparators import GoToGoalPolicy, OlfatiSaberPolicy, ReynoldsPolicy
from baselines.lee_chong import (
    BEHAVIORS,
    DEFAULT_READING,
    READINGS,
    ControllerChoices,
    LeeChongPolicy,
)

__all__ = [
    "BEHAVIORS",
    "DEFAULT_READING",
    "READINGS",
    "BatchPolicy",
    "ControllerChoices",
    "GoToGoalPolicy",
    "LeeChongPolicy",
    "OlfatiSaberPolicy",
    "ReynoldsPolicy",
]
