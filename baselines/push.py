"""The rules plus a constant push along G: the hand-made control of a learned correction.

A residual policy learned on the rules (``training.sb3.residual``) turned out to add a
nearly constant push along the goal direction (issue 25). ``PushedRulesPolicy`` makes that
push by hand: each robot's action is the rule controller's plus ``push`` times its sensed
goal direction G (a unit vector in its own frame, ``ObservationLayout.goal``), capped to
norm 1 as a residual's is (``baselines.base.cap_sum``). ``push`` is a fraction of a step:
``push=0.02`` adds 0.02 × max_step along G before the cap. Swept over ``push`` it traces the
rules' speed-for-cohesion frontier, the bar a learned method must pass: the spec
``rules+push:C`` (``training.evaluation.specs``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.base import BatchPolicy, cap_sum
from baselines.lee_chong import DEFAULT_READING, LeeChongPolicy
from swarm_env.checks import as_float
from swarm_env.params import FlockingParams


class PushedRulesPolicy(BatchPolicy):
    """``LeeChongPolicy(env, reading=reading, **choices)`` plus ``push`` × G per robot.

    Args:
        env: the env it acts in (its ``params`` fix the observation layout).
        push: the push along G as a fraction of max_step, in [0, 1].
        reading: the rule controller's reading (``baselines.READINGS``).
        params: the env's parameters, when there is no ``env`` (as ``LeeChongPolicy``).
        **choices: ``ControllerChoices`` fields set over the reading.
    """

    def __init__(
        self,
        env: Any = None,
        *,
        push: float,
        reading: str = DEFAULT_READING,
        params: FlockingParams | None = None,
        **choices: Any,
    ) -> None:
        self.push = as_float("push", push, ge=0.0, le=1.0)
        self.rules = LeeChongPolicy(env, reading=reading, params=params, **choices)
        self.goal = self.rules.layout.goal
        self.behaviors = self.rules.behaviors

    @property
    def last_behavior(self) -> np.ndarray:
        """The rule controller's behaviour code per robot at its last step."""
        return self.rules.last_behavior

    def act(self, batch: np.ndarray) -> np.ndarray:
        """(N, obs_dim) observations -> the rules' (N, 2) actions plus the push, capped."""
        batch = np.asarray(batch)
        return cap_sum(self.rules.act(batch), self.push * batch[:, self.goal])
