"""The rules plus a constant push along G (``rules+push:C``) and the rules with choices set
(``rules:KEY=VALUE,...``): the hand-made controls a learned correction is judged against."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import LeeChongPolicy
from baselines.push import PushedRulesPolicy
from swarm_env import flocking_v0
from swarm_env.episode import run_episode
from training.evaluation.specs import policy_from_spec, policy_name

ENV = {"scenario": "fig7", "n_robots": 30, "max_cycles": 40}


def test_a_zero_push_is_the_rules_bit_for_bit() -> None:
    rules, _ = run_episode(ENV, 3, policy_from_spec("rules"))
    pushed, _ = run_episode(ENV, 3, policy_from_spec("rules+push:0"))
    assert np.array_equal(rules.final_positions, pushed.final_positions)
    assert rules.summary() == pushed.summary()


def test_the_push_is_added_along_each_robots_sensed_goal_and_capped() -> None:
    env = flocking_v0.parallel_env(**ENV)
    obs, _ = env.reset(seed=1)
    batch = np.stack([obs[a] for a in env.agents])
    rules = LeeChongPolicy(env).act(batch).astype(np.float64)
    goal = batch[:, env.unwrapped.params.layout.goal].astype(np.float64)
    got = PushedRulesPolicy(env, push=0.25).act(batch)
    want = rules + 0.25 * goal
    norm = np.hypot(want[:, 0], want[:, 1])
    want /= np.where(norm > 1 + 1e-6, norm, 1.0)[:, None]
    np.testing.assert_array_equal(got, want.astype(np.float32))
    assert (np.hypot(got[:, 0], got[:, 1]) <= 1 + 1e-6).all()
    assert not np.array_equal(got, rules.astype(np.float32))  # the push did something


def test_a_push_moves_the_swarm_further_along_g() -> None:
    rules, _ = run_episode(ENV, 3, policy_from_spec("rules"))
    pushed, _ = run_episode(ENV, 3, policy_from_spec("rules+push:0.3"))
    assert pushed.goal_progress[-1] > rules.goal_progress[-1]


def test_rules_choices_from_a_spec() -> None:
    env = flocking_v0.parallel_env(**ENV)
    policy = policy_from_spec("rules:drift=0.5,navigation=literal")(env)
    assert policy.choices.drift == 0.5 and policy.choices.navigation == "literal"
    pushed = policy_from_spec("rules+push:0.1,drift=0.2")(env)
    assert pushed.push == 0.1 and pushed.rules.choices.drift == 0.2
    assert policy_name("rules:drift=0.5") == "rules-drift-0.5"
    assert policy_name("rules+push:0.02") == "rules+push-0.02"


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("rules+push:x", "a number in"),
        ("rules+push:1.5", "push must be"),
        ("rules+push:-0.1", "push must be"),
        ("rules:drift=2", "drift must be"),
        ("rules:nosuch=1", "unknown key 'nosuch'"),
        ("rules:drift=0.5,drift=0.6", "given twice"),
        ("rules:drift", "unknown reading"),
        ("rules:drift=", "KEY=VALUE"),
    ],
)
def test_bad_specs_are_refused_by_name(spec: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        policy_from_spec(spec)
