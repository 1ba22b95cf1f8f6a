"""The comparators every learned policy should beat: stand still, and act at random.

Both satisfy ``swarm_env.episode.Policy`` and are built like any policy factory,
``Policy(env)``, so the evaluation harness scores them as it scores the rule controller.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.base import BatchPolicy


class ZeroPolicy(BatchPolicy):
    """Every robot stays put: action (0, 0)."""

    def __init__(self, env: Any = None) -> None:
        pass

    def act(self, batch: np.ndarray) -> np.ndarray:
        """(N, obs_dim) observations -> (N, 2) float32 zeros."""
        return np.zeros((len(batch), 2), dtype=np.float32)


class RandomPolicy(BatchPolicy):
    """Uniform random actions in [-1, 1]² per robot, from its own seeded generator.

    The generator is seeded from ``(seed, 1)`` (a ``SeedSequence``), not ``seed`` alone, so
    its stream is not the env's ``default_rng(seed)`` stream that drew the start positions.
    """

    def __init__(self, env: Any = None, seed: int = 0) -> None:
        self.seed(seed)

    def seed(self, seed: int) -> None:
        """Restart the action stream for an episode seeded ``seed`` (an int >= 0)."""
        self._rng = np.random.default_rng([int(seed), 1])

    def act(self, batch: np.ndarray) -> np.ndarray:
        """(N, obs_dim) observations -> (N, 2) float32 uniform random actions, one draw per
        call."""
        return self._rng.uniform(-1.0, 1.0, size=(len(batch), 2)).astype(np.float32)
