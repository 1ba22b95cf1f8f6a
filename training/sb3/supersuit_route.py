"""The PettingZoo tutorial route to SB3 through SuperSuit, with its two faults fixed.

The route (PettingZoo's SB3 tutorial)::

    env = flocking_v0.parallel_env(**kwargs)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)          # one sub-env per robot
    venv = ss.concat_vec_envs_v1(venv, n_copies, num_cpus=0, base_class="stable_baselines3")

gives an ``SB3VecEnvWrapper`` around a ``ConcatVecEnv``. Measured with SuperSuit 3.11.0 and
SB3 2.9.2 (``tests/test_training.py`` keeps checking both):

1. ``PPO(..., seed=0)`` raises ``AttributeError: 'ConcatVecEnv' object has no attribute
   'seed'``: SB3's ``set_random_seed`` calls ``env.seed(seed)``, ``SB3VecEnvWrapper``
   inherits ``VecEnvWrapper.seed``, which forwards to the ``ConcatVecEnv``, which can only
   be seeded through ``reset(seed=)``.
2. Time limits reach SB3 as terminal states: ``SB3VecEnvWrapper.step_wait`` returns
   ``dones = terminations | truncations`` and drops the truncation flag, so no info ever
   has ``"TimeLimit.truncated"``. PPO then does not bootstrap ``V(terminal_observation)``
   at a timeout (stable-baselines3 GitHub issue #633), and its value targets treat the
   last steps of every episode as if the world ended there.

``FixedSB3VecEnvWrapper`` fixes both without patching SuperSuit globally: ``seed(s)``
stores the seed and the next ``reset()`` calls ``ConcatVecEnv.reset(seed=s)`` (copy ``i``
gets ``s + i``, the same rule as ``FlockingVecEnv``), and ``step_wait`` sets
``infos[i]["TimeLimit.truncated"]`` from the truncation flag. ``training.sb3.vec_env`` is the
faster, recommended path (docs/training.md); this module is for users who want the
tutorial route or must compare against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import supersuit as ss
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from swarm_env import flocking_v0


class FixedSB3VecEnvWrapper(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper, made seedable and truncation-aware (see the module doc).

    Args:
        venv: the ``ConcatVecEnv`` (or any SuperSuit gymnasium-style vector env) that
            ``SB3VecEnvWrapper`` would wrap.
        mark_truncation: set ``"TimeLimit.truncated"`` in the infos; False reproduces the
            original behaviour (kept for measuring what the flag changes).
    """

    def __init__(self, venv: Any, mark_truncation: bool = True) -> None:
        super().__init__(venv)
        self.mark_truncation = mark_truncation
        self._pending_seed: int | None = None

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy ``i`` with ``seed + i`` at the next ``reset()`` (SB3's semantics)."""
        self._pending_seed = seed
        if seed is None:
            return [None] * self.num_envs
        return [seed] * self.num_envs

    def reset(self, seed: int | None = None, options: dict | None = None) -> VecEnvObs:
        """Reset, with a seed given here or stored by ``seed()`` (used once)."""
        if seed is None:
            seed, self._pending_seed = self._pending_seed, None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations

    def step_wait(self) -> VecEnvStepReturn:
        """As SuperSuit's, plus ``"TimeLimit.truncated"`` on time limits."""
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        terminated = np.asarray(terminations, dtype=bool)
        truncated = np.asarray(truncations, dtype=bool)
        dones = terminated | truncated
        if self.mark_truncation:
            for i in np.flatnonzero(dones):  # robots whose episode ended this step
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return observations, rewards, dones, infos


def make_supersuit_vec_env(
    n_copies: int = 1, *, fixed: bool = True, **env_kwargs: Any
) -> SB3VecEnvWrapper:
    """The tutorial route over ``n_copies`` copies of ``flocking_v0.parallel_env(**env_kwargs)``.

    ``fixed=True`` (default) returns a ``FixedSB3VecEnvWrapper``; ``fixed=False`` returns
    SuperSuit's own ``SB3VecEnvWrapper``, faults included.
    """
    env = flocking_v0.parallel_env(**env_kwargs)
    if env.unwrapped.params.failure_rate > 0.0:
        # SuperSuit's MarkovVectorEnv asserts a fixed set of agents and fails mid-episode.
        raise ValueError(
            "the SuperSuit route cannot run with failure_rate > 0 (MarkovVectorEnv needs a "
            "fixed set of agents); use training.sb3.vec_env.FlockingVecEnv, which keeps fixed "
            "shapes"
        )
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, n_copies, num_cpus=0, base_class="stable_baselines3")
    if not fixed:
        return venv
    return FixedSB3VecEnvWrapper(venv.venv)
