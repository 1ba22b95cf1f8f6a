"""``baselines.BatchPolicy``: one base for every policy (dict form, norm cap, seeding)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import BatchPolicy, GoToGoalPolicy, LeeChongPolicy, OlfatiSaberPolicy, ReynoldsPolicy
from baselines.base import cap_norm, observation_batch
from baselines.simple import RandomPolicy, ZeroPolicy
from swarm_env import flocking_v0


class Half(BatchPolicy):
    """A new policy writes ``act`` and nothing else."""

    def act(self, batch: np.ndarray) -> np.ndarray:
        return np.full((len(batch), 2), 0.5, dtype=np.float32)


def test_a_policy_that_writes_only_act_runs_through_the_env_api() -> None:
    env = flocking_v0.parallel_env(n_robots=5, max_cycles=3)
    obs, _ = env.reset(seed=0)
    policy = Half()
    policy.seed(3)  # nothing to seed: accepted
    while env.agents:
        actions = policy(obs)
        assert list(actions) == list(obs)
        assert all(a.tolist() == [0.5, 0.5] for a in actions.values())
        obs, *_ = env.step(actions)
    assert policy({}) == {}


@pytest.mark.parametrize(
    "make",
    [LeeChongPolicy, OlfatiSaberPolicy, ReynoldsPolicy, GoToGoalPolicy, ZeroPolicy, RandomPolicy],
)
def test_every_policy_of_baselines_is_a_batch_policy(make: type) -> None:
    env = flocking_v0.parallel_env(n_robots=6, max_cycles=2)
    obs, _ = env.reset(seed=1)
    policy = make(env)
    assert isinstance(policy, BatchPolicy)
    batch = np.array(list(obs.values()))
    if make is RandomPolicy:
        policy.seed(7)
    expected = policy.act(batch)
    if make is RandomPolicy:
        policy.seed(7)  # the same stream again
    got = policy(obs)
    assert list(got) == list(obs)
    np.testing.assert_array_equal(np.array(list(got.values())), expected)


def test_the_training_policies_are_batch_policies() -> None:
    pytest.importorskip("stable_baselines3")
    from training.evaluation.specs import SB3Policy
    from training.sb3.residual import ResidualPolicy

    assert issubclass(SB3Policy, BatchPolicy) and issubclass(ResidualPolicy, BatchPolicy)


def test_the_rules_report_no_behaviour_when_no_robot_is_left() -> None:
    env = flocking_v0.parallel_env(n_robots=4, max_cycles=2)
    obs, _ = env.reset(seed=0)
    rules = LeeChongPolicy(env)
    rules(obs)
    assert len(rules.last_behavior) == 4
    assert rules({}) == {} and rules.last_behavior.shape == (0,)


def test_observation_batch_names_the_agent_whose_observation_is_odd() -> None:
    good = np.zeros(4, dtype=np.float32)
    keys, batch = observation_batch({"a": good, "b": good + 1})
    assert keys == ["a", "b"] and batch.shape == (2, 4) and batch.dtype == np.float32
    with pytest.raises(ValueError, match=r"a has shape \(4,\), b has shape \(3,\)"):
        observation_batch({"a": good, "b": good[:3]})
    with pytest.raises(ValueError, match=r"one 1-D array per agent.*a has shape \(2, 2\)"):
        observation_batch({"a": good.reshape(2, 2), "b": good.reshape(2, 2)})


def test_cap_norm_keeps_the_direction_and_leaves_short_actions_alone() -> None:
    out = cap_norm(np.array([[3.0, 4.0], [0.3, -0.4], [0.0, 0.0]]))
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.3, -0.4], [0.0, 0.0]], rtol=1e-6)
