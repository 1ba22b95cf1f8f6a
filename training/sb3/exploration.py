"""Exploration shared by the robots of a world (``[ppo] exploration_share``).

SB3's PPO draws each sub-env's Gaussian noise independently. Here every sub-env is one robot
(``FlockingVecEnv``: sub-env ``i`` is robot ``i % n_robots`` of world ``i // n_robots``), so
no robot's noise is related to another's, and a change that pays only when the whole swarm
makes it together (moving faster along G while keeping the lattice) is never tried: one
robot moving faster bends its lattice and is docked for it (docs/results.md, "Why the
learned policies are slower than the rules").

``SharedNoiseGaussian`` mixes a part common to a world into each robot's noise::

    action_i = mean_i + std * (sqrt(share) * eps_world + sqrt(1 - share) * eta_i)

with ``eps_world`` and ``eta_i`` standard normal, drawn afresh at every step. Each robot's
action is still distributed N(mean_i, std²), so the log-probabilities, the entropy and the
PPO ratio are SB3's, unchanged; only the samples of the robots of one world are correlated
(correlation ``share``). The noise is drawn in each robot's own frame, which is one world
direction for all robots only with ``frame = "goal"`` (``TrainConfig`` refuses other frames).

It acts only while PPO collects its rollouts: ``sample()`` on a batch whose size is not a
whole number of worlds (``predict`` on one observation, say) draws independent noise, and a
saved model loads with SB3's own ``DiagGaussianDistribution``.
"""

from __future__ import annotations

import math

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.distributions import DiagGaussianDistribution

__all__ = ["SharedNoiseGaussian", "install_shared_exploration"]


class SharedNoiseGaussian(DiagGaussianDistribution):
    """A diagonal Gaussian whose samples share ``share`` of their variance within each group
    of ``group`` consecutive rows (the robots of one world).

    Args:
        action_dim: the action's size.
        group: rows per world (``n_robots``), >= 1.
        share: the common part of each row's noise variance, in [0, 1]; 0 is SB3's
            independent noise.
    """

    def __init__(self, action_dim: int, group: int, share: float) -> None:
        super().__init__(action_dim)
        if not isinstance(group, int) or group < 1:
            raise ValueError(f"group must be an int >= 1, got {group!r}")
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"share must be in [0, 1], got {share!r}")
        self.group = group
        self.share = float(share)

    def sample(self) -> torch.Tensor:
        """Actions drawn as mean + std·noise, the noise sharing ``share`` of its variance within
        each world (SB3's own draw if ``share`` is 0 or the rows are not whole worlds)."""
        mean, std = self.distribution.mean, self.distribution.stddev
        rows = mean.shape[0]
        if self.share == 0.0 or mean.dim() != 2 or rows % self.group != 0:
            return super().sample()
        own = torch.randn_like(mean)
        common = torch.randn(rows // self.group, 1, mean.shape[1], dtype=mean.dtype)
        common = common.expand(-1, self.group, -1).reshape(mean.shape)
        noise = math.sqrt(self.share) * common + math.sqrt(1.0 - self.share) * own
        return mean + std * noise


def install_shared_exploration(model: PPO, n_robots: int, share: float) -> None:
    """Make ``model``'s policy sample with ``SharedNoiseGaussian`` (groups of ``n_robots``).

    Nothing changes for ``share = 0``. The policy's weights and saved form are untouched:
    only the object that draws its actions is replaced, so call this again after loading a
    checkpoint to resume with the same exploration.
    """
    if share == 0.0:
        return
    dist = model.policy.action_dist
    if type(dist) is not DiagGaussianDistribution:
        raise TypeError(
            f"shared exploration needs SB3's DiagGaussianDistribution, the policy has "
            f"{type(dist).__name__}"
        )
    model.policy.action_dist = SharedNoiseGaussian(dist.action_dim, n_robots, share)
