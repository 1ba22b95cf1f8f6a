"""The reward's ``swarm`` term: -w for a robot outside its world's largest swarm."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env import flocking_v0
from swarm_env.metrics import swarm_labels
from swarm_env.params import FlockingParams
from swarm_env.rewards import TERMS, outside_largest_swarm

LINK = FlockingParams().link_distance


def test_robots_outside_the_largest_swarm_are_marked() -> None:
    # Three robots in a row 1 apart (one swarm), two far away (another), one alone.
    positions = np.array([[0, 0], [1, 0], [2, 0], [50, 0], [51, 0], [0, 80]], float)
    assert swarm_labels(positions, LINK)[0] == 3
    np.testing.assert_array_equal(outside_largest_swarm(positions, LINK), [0, 0, 0, 1, 1, 1])
    one = np.array([[0, 0], [1, 0], [1.5, 0.8]], float)
    np.testing.assert_array_equal(outside_largest_swarm(one, LINK), [0, 0, 0])


def test_a_tie_keeps_the_swarm_of_the_lowest_robot_index() -> None:
    positions = np.array([[50, 0], [51, 0], [0, 0], [1, 0]], float)
    np.testing.assert_array_equal(outside_largest_swarm(positions, LINK), [0, 0, 1, 1])


def test_failed_robots_get_nothing_and_link_nobody() -> None:
    # Robot 1 bridges 0 and 2; once it fails, 0 is alone and 2-3 is the largest swarm.
    positions = np.array([[0, 0], [1.2, 0], [2.4, 0], [3.4, 0]], float)
    alive = np.array([True, False, True, True])
    np.testing.assert_array_equal(outside_largest_swarm(positions, LINK), [0, 0, 0, 0])
    np.testing.assert_array_equal(outside_largest_swarm(positions, LINK, alive), [1, 0, 0, 0])
    none = np.zeros(4, bool)
    np.testing.assert_array_equal(outside_largest_swarm(positions, LINK, none), [0, 0, 0, 0])


def split_env(weight: float):  # type: ignore[no-untyped-def]
    env = flocking_v0.parallel_env(
        scenario="open", n_robots=5, reward_weights={"swarm": weight}, max_cycles=5
    )
    # Robots 0-2 a lattice triangle and a neighbour, robots 3-4 a pair 30 d_u away.
    positions = np.array([[0, 0], [1, 0], [0.5, 0.87], [30, 0], [31, 0]], float)
    _, infos = env.reset(seed=0, options={"positions": positions})
    return env, infos


@pytest.mark.parametrize("weight", [0.0, 2.5])
def test_the_env_pays_the_term_in_its_reward_and_infos(weight: float) -> None:
    env, infos = split_env(weight)
    assert TERMS[-1] == "swarm"
    assert all(info["swarm"] == 0.0 for info in infos.values())  # no step yet
    zero = {a: np.zeros(2, np.float32) for a in env.agents}
    _, rewards, _, _, infos = env.step(zero)
    swarm = np.array([infos[a]["swarm"] for a in env.agents])
    np.testing.assert_array_equal(swarm, -weight * np.array([0, 0, 0, 1, 1]))
    for a in env.agents:
        assert rewards[a] == pytest.approx(sum(infos[a][t] for t in TERMS))


def test_the_term_is_off_by_default() -> None:
    assert FlockingParams().reward_weights.swarm == 0.0
