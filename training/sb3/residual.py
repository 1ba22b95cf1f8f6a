"""Residual policies: the rule controller's action plus a learned correction.

Residual policy learning (Silver, Allen, Tenenbaum & Kaelbling 2018; Johannink et al.,
ICRA 2019) trains a policy ``r(o)`` whose action is added to a fixed base controller's:

    a = cap(base(o) + scale * clip(r(o), -1, 1)),    cap(x) = x / max(1, |x|)

Here the base is the paper's rule controller (``baselines.lee_chong.LeeChongPolicy`` under a
named reading), which is memoryless and acts from the same observation, so the residual
policy is as decentralised as the rules: no robot reads anything but its own observation.
At ``r = 0`` it is the rules exactly, so PPO starts from the rules' behaviour (their lattice,
their one swarm) and only has to learn where to depart from it, by at most ``scale`` of
``max_step`` per component. ``cap`` is the rules' own cap at norm 1 (``LeeChongPolicy.act``).

``[residual] base = "rules"`` in a training config turns it on (``training.runs.config.
ResidualConfig``). ``ResidualActions`` is the training side: a VecEnv wrapper that takes
the learned ``r`` as the agent's action and steps the worlds with ``a``; SB3 sees an
ordinary Box action, so PPO's log-probabilities are those of ``r``. ``ResidualPolicy`` is the
evaluation side: ``model:PATH`` of such a run (``training.evaluation.specs.model_policy`` reads
the ``[residual]`` table of the config beside the model) acts with ``a`` through the
PettingZoo API, and reports the rule controller's behaviour codes, so ``swarm-env run`` colours
its robots as it does the rules'.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from baselines.base import BatchPolicy, cap_sum
from baselines.lee_chong import LeeChongPolicy

BaseAct = Callable[[np.ndarray], np.ndarray]

ALONE = (
    "this model is a residual on the rule controller: its network gives only the correction "
    "r, and acting with it alone is not the policy it was trained as (a = cap(rules + "
    "scale * r)). Load it as a policy with training.evaluation.specs.policy_from_spec("
    "'model:PATH'), or swarm-env evaluate/run --policy model:PATH, which read the [residual] "
    "table of the run's config.toml"
)
"""What ``ResidualMlpPolicy.predict`` says to a caller that loaded the model bare."""


class ResidualMlpPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` for a residual run, saved as such in the model zip, so that a bare
    ``PPO.load(...).predict(...)`` is refused with ``ALONE`` instead of acting as the
    correction alone. Training never calls ``predict`` (PPO samples through ``forward``);
    ``training.evaluation.specs.model_policy`` composes the rules with it and sets
    ``with_base`` before it acts. Models saved before this class existed are plain
    ``MlpPolicy`` zips: docs/policies.md says how to load every residual model."""

    with_base = False
    """Set by the loader that adds the rules; until then ``predict`` refuses."""

    def predict(self, *args: Any, **kwargs: Any) -> Any:
        """``ActorCriticPolicy.predict``, once a loader has put the rules beside it."""
        if not self.with_base:
            raise RuntimeError(ALONE)
        return super().predict(*args, **kwargs)


def compose(base: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """``cap(base + scale * clip(residual, -1, 1))`` per row, float32: (N, 2) -> (N, 2).

    The cap keeps the sum's direction (the world would otherwise clip each component first,
    ``swarm_env.world``): ``baselines.base.cap_sum``, which leaves a norm within 1e-6 of 1
    to the world's own cap, so that a zero residual passes the base's float32 action
    through bit for bit."""
    return cap_sum(base, scale * np.clip(residual, -1.0, 1.0))


class ResidualActions(VecEnvWrapper):
    """A VecEnv whose actions are residuals on ``base_act`` (see the module doc).

    ``base_act`` maps the ``(num_envs, obs_dim)`` observations the agent last saw to the base
    controller's ``(num_envs, 2)`` actions; each step the wrapped VecEnv is stepped with
    ``compose(base_act(obs), actions, scale)``. The observations kept are those returned by
    ``reset`` and ``step_wait`` (after an automatic reset, the new episode's first), which are
    the ones the agent's next actions answer. It must wrap the raw env, inside any
    observation normalisation, since the base reads raw observations.
    """

    def __init__(self, venv: VecEnv, base_act: BaseAct, scale: float) -> None:
        super().__init__(venv)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"ResidualActions: scale must be a finite number > 0, got {scale!r}")
        self.base_act = base_act
        self.scale = float(scale)
        self._obs: np.ndarray | None = None

    def reset(self) -> Any:
        """Reset the wrapped VecEnv; its observations are kept for the base controller."""
        obs = self.venv.reset()
        assert isinstance(obs, np.ndarray)  # FlockingVecEnv's flat (num_envs, obs_dim) batch
        self._obs = obs
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Step the wrapped VecEnv with ``compose(base_act(obs), actions, scale)``, ``obs`` the
        last observations and ``actions`` the (num_envs, 2) residuals."""
        if self._obs is None:
            raise RuntimeError("ResidualActions: step_async() before reset()")
        residual = np.asarray(actions, dtype=np.float64)
        if residual.shape != (self.num_envs, 2):
            raise ValueError(
                f"ResidualActions: actions must have shape ({self.num_envs}, 2), got "
                f"{residual.shape}"
            )
        self.venv.step_async(compose(self.base_act(self._obs), residual, self.scale))

    def step_wait(self) -> VecEnvStepReturn:
        """The wrapped VecEnv's step results; their observations are kept for the base
        controller."""
        obs, rewards, dones, infos = self.venv.step_wait()
        assert isinstance(obs, np.ndarray)
        self._obs = obs
        return obs, rewards, dones, infos


class ResidualPolicy(BatchPolicy):
    """A residual model acting through the PettingZoo API: ``compose(rules(o), model(o))``.

    ``learned`` is the policy of the residual (e.g. ``training.evaluation.specs.SB3Policy``),
    ``rules`` the base controller (a ``LeeChongPolicy`` built on the same env). Both act on
    the same observation batch, so both see exactly what the robot sees.
    """

    def __init__(self, learned: BatchPolicy, rules: LeeChongPolicy, scale: float) -> None:
        self.learned = learned
        self.rules = rules
        self.scale = float(scale)

    @property
    def behaviors(self) -> tuple[str, ...]:
        """The rule controller's behaviour names (``swarm-env run`` colours robots by them)."""
        return self.rules.behaviors

    @property
    def last_behavior(self) -> Any:
        """The rule controller's behaviour codes of the last call."""
        return self.rules.last_behavior

    def act(self, batch: np.ndarray) -> np.ndarray:
        """(N, obs_dim) observations -> (N, 2) float32 ``compose(rules, learned)``."""
        return compose(self.rules.act(batch), self.learned.act(batch), self.scale)

    def seed(self, seed: int) -> None:
        """Seed both parts (neither draws at random today)."""
        self.rules.seed(seed)
        self.learned.seed(seed)

    def no_agents(self) -> None:
        """Keeps the rules' ``last_behavior`` consistent (empty)."""
        self.rules.no_agents()
