"""flocking_v0: the versioned public module (PettingZoo convention).

    from swarm_env import flocking_v0
    env = flocking_v0.parallel_env(n_robots=100, scenario="fig7")   # ParallelEnv
    aec = flocking_v0.env(n_robots=10)                               # AEC form

The keyword arguments are the fields of ``swarm_env.params.FlockingParams``, plus ``goal``
(``"point"``, the default: the scenario's light source at its point; ``"direction"``: at
infinity, one direction for every robot; docs/goal.md); see ``FlockingEnv``'s docstring for
the spaces, rewards and episode end.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper
from pettingzoo.utils.env import AECEnv

from swarm_env.env import FlockingEnv

__all__ = ["FlockingEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> FlockingEnv:
    """The flocking ParallelEnv."""
    return FlockingEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC form through PettingZoo's conversion wrapper, without order enforcing."""
    return parallel_to_aec_wrapper(FlockingEnv(**kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The AEC form with PettingZoo's order-enforcing wrapper.

    ``pettingzoo.utils.aec_to_parallel(env())`` gives back the original ParallelEnv: the
    conversions undo each other rather than stack.
    """
    return parallel_to_aec(FlockingEnv(**kwargs))
