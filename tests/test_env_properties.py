"""Stricter properties of the env than PettingZoo's battery checks."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from swarm_env import flocking_v0
from swarm_env.obstacles import ObstacleField
from swarm_env.rewards import TERMS


def random_rollout(env, seed: int, steps: int) -> list[np.ndarray]:
    """Positions after each step under seeded random actions."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1)
    out = []
    for _ in range(steps):
        acts = rng.uniform(-1, 1, (len(env.agents), 2))
        env.step(dict(zip(env.agents, acts)))
        out.append(env.unwrapped.positions)
    return out


@pytest.mark.parametrize("scenario", ["open", "fig7", "fig9", "corridor"])
@pytest.mark.parametrize("frame", ["goal", "random"])
def test_observations_inside_space_every_step(scenario: str, frame: str) -> None:
    env = flocking_v0.parallel_env(n_robots=40, scenario=scenario, frame=frame, max_cycles=80)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    space = env.observation_space(env.agents[0])
    while env.agents:
        for a, o in obs.items():
            assert o.dtype == np.float32 and space.contains(o), (a, o)
        acts = {a: rng.uniform(-1.5, 1.5, 2) for a in env.agents}  # some out of range
        obs, *_ = env.step(acts)


def test_observation_space_is_the_same_object() -> None:
    env = flocking_v0.parallel_env(n_robots=5, scenario="open")
    assert env.observation_space("robot_0") is env.observation_space("robot_0")
    assert env.action_space("robot_3") is env.action_space("robot_3")


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(scenario="fig7"),
        dict(scenario="fig9", activation="asynchronous", frame="random"),
    ],
)
def test_same_seed_same_200_step_rollout_exactly(kwargs: dict) -> None:
    a = random_rollout(flocking_v0.parallel_env(n_robots=60, max_cycles=300, **kwargs), 7, 200)
    b = random_rollout(flocking_v0.parallel_env(n_robots=60, max_cycles=300, **kwargs), 7, 200)
    for pa, pb in zip(a, b):
        np.testing.assert_array_equal(pa, pb)


def test_different_seeds_differ() -> None:
    env = flocking_v0.parallel_env(n_robots=30, scenario="open")
    _o1, _ = env.reset(seed=1)
    p1 = env.unwrapped.positions
    _o2, _ = env.reset(seed=2)
    assert not np.array_equal(p1, env.unwrapped.positions)


def test_reset_seed_reproduces_generator_state() -> None:
    env = flocking_v0.parallel_env(n_robots=10, scenario="open", frame="random")
    env.reset(seed=5)
    s1 = env.unwrapped.np_random.bit_generator.state
    env.reset(seed=5)
    assert env.unwrapped.np_random.bit_generator.state == s1


@pytest.mark.parametrize("scenario", ["fig7", "fig9", "corridor"])
def test_no_robot_inside_an_obstacle_over_long_random_rollouts(scenario: str) -> None:
    env = flocking_v0.parallel_env(n_robots=80, scenario=scenario, max_cycles=400)
    env.reset(seed=11)
    rng = np.random.default_rng(1)
    world = env.unwrapped.world
    # Push the swarm toward the obstacles: actions biased along the goal direction.
    for _ in range(400):
        acts = np.clip(rng.normal([0.8, 0.0], 0.6, (80, 2)), -1, 1)
        env.step(dict(zip(env.agents, acts)))
        assert not world.field.contains(world.positions).any(), world.t
    assert world.contact_count > 0  # the test did reach obstacles


def test_moving_obstacle_pushes_robots_out() -> None:
    env = flocking_v0.parallel_env(n_robots=60, scenario="fig9", max_cycles=800)
    env.reset(seed=0)
    world = env.unwrapped.world
    # Park robots in the obstacle's path and keep them still: only pushes move them.
    block = world.field.polygons[0]
    y = block[:, 1].mean()
    positions = np.column_stack([np.linspace(-10, 10, 60), np.full(60, y)])
    x0, x1 = block[:, 0].min(), block[:, 0].max()
    positions[(positions[:, 0] > x0 - 0.5) & (positions[:, 0] < x1 + 0.5)] += [0, 5]
    env.reset(seed=0, options={"positions": positions})
    for _ in range(700):
        env.step({a: np.zeros(2) for a in env.agents})
        assert not world.field.contains(world.positions).any()
    assert world.contact_count > 0


def test_translating_the_world_leaves_observations_unchanged() -> None:
    env = flocking_v0.parallel_env(n_robots=50, scenario="fig7")
    obs, _ = env.reset(seed=4)
    p = env.unwrapped.positions
    offset = np.array([37.25, -12.5])
    moved = env.unwrapped.params.scenario.transformed(0.0, offset)
    env2 = flocking_v0.parallel_env(n_robots=50, scenario=moved)
    obs2, _ = env2.reset(seed=4, options={"positions": p + offset})
    for a in env.agents:
        np.testing.assert_allclose(obs[a], obs2[a], atol=1e-4)


def test_rotating_the_world_leaves_goal_frame_observations_unchanged() -> None:
    env = flocking_v0.parallel_env(n_robots=50, scenario="fig7")
    obs, _ = env.reset(seed=4)
    p = env.unwrapped.positions
    angle = 0.7
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    env2 = flocking_v0.parallel_env(
        n_robots=50, scenario=env.unwrapped.params.scenario.transformed(angle)
    )
    obs2, _ = env2.reset(seed=4, options={"positions": p @ rot.T})
    for a in env.agents:
        np.testing.assert_allclose(obs[a], obs2[a], atol=1e-4)


def test_reordering_robots_reorders_observations() -> None:
    env = flocking_v0.parallel_env(n_robots=40, scenario="fig7")
    obs, _ = env.reset(seed=2)
    p = env.unwrapped.positions
    perm = np.random.default_rng(0).permutation(40)
    obs2, _ = env.reset(seed=2, options={"positions": p[perm]})
    for new_i, old_i in enumerate(perm):
        np.testing.assert_allclose(obs2[f"robot_{new_i}"], obs[f"robot_{old_i}"], atol=1e-6)


def test_actions_are_in_the_robot_frame_and_bounded() -> None:
    env = flocking_v0.parallel_env(n_robots=3, scenario="open", frame="random")
    env.reset(seed=0)
    world = env.unwrapped.world
    p0 = env.unwrapped.positions
    env.step({a: np.array([5.0, 0.0]) for a in env.agents})  # clipped to norm 1
    moved = env.unwrapped.positions - p0
    step = env.unwrapped.params.max_step
    np.testing.assert_allclose(np.hypot(*moved.T), step, rtol=1e-9)
    heading = np.column_stack([np.cos(world.frame_angles), np.sin(world.frame_angles)])
    np.testing.assert_allclose(moved, step * heading, atol=1e-12)
    # (1, 1) is clipped per component, then its norm capped at 1.
    p0 = env.unwrapped.positions
    env.step({a: np.array([3.0, 3.0]) for a in env.agents})
    np.testing.assert_allclose(np.hypot(*(env.unwrapped.positions - p0).T), step)


def test_goal_frame_puts_goal_on_x_axis() -> None:
    # The light source at infinity: every robot senses the axis G, its own x axis.
    env = flocking_v0.parallel_env(n_robots=5, scenario="open", goal="direction")
    obs, _ = env.reset(seed=0)
    g = env.unwrapped.layout.goal
    for o in obs.values():
        np.testing.assert_allclose(o[g], [1.0, 0.0], atol=1e-7)


def test_neighbour_slots_are_the_nearest_within_sb() -> None:
    env = flocking_v0.parallel_env(n_robots=200, scenario="open", n_neighbors=6)
    obs, _ = env.reset(seed=9)
    p = env.unwrapped.positions
    lay = env.unwrapped.layout
    sb = env.unwrapped.params.sensing_radius
    for i in (0, 17, 199):
        d = np.hypot(*(p - p[i]).T)
        d[i] = np.inf
        expected = np.sort(d[d <= sb])[:6]
        o = obs[f"robot_{i}"]
        rel = o[lay.neighbors].reshape(6, 2)
        mask = o[lay.neighbor_mask].astype(bool)
        np.testing.assert_allclose(np.hypot(*rel[mask].T), expected, atol=1e-5)


def test_lidar_matches_obstacle_field() -> None:
    env = flocking_v0.parallel_env(n_robots=100, scenario="corridor", n_lidar_rays=8)
    obs, _ = env.reset(seed=0)
    positions = np.array([[0.0, 8.0], [-5.0, 9.0], [0.0, -10.0]])
    pad = np.vstack([positions, env.unwrapped.positions[3:] + np.array([0.0, -60.0])])
    obs, _ = env.reset(seed=0, options={"positions": pad})
    lidar = obs["robot_1"][env.unwrapped.layout.lidar]
    # robot 1 at (-5, 9): the wall's lower face y=10 is 1 away straight ahead (ray 0 = +y)
    assert lidar[0] == pytest.approx(1.0, abs=1e-5)
    assert lidar[4] == pytest.approx(env.unwrapped.params.sensing_radius)  # behind: nothing
    assert isinstance(env.unwrapped.world.field, ObstacleField)


def test_asynchronous_activation_moves_about_p_of_the_robots() -> None:
    env = flocking_v0.parallel_env(
        n_robots=400, scenario="open", activation="asynchronous", activation_prob=0.25
    )
    env.reset(seed=0)
    p0 = env.unwrapped.positions
    env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    moved = np.hypot(*(env.unwrapped.positions - p0).T) > 0
    assert 0.18 < moved.mean() < 0.32


def test_truncation_at_max_cycles_and_fixed_agent_set() -> None:
    env = flocking_v0.parallel_env(n_robots=4, scenario="open", max_cycles=5)
    env.reset(seed=0)
    for t in range(5):
        assert len(env.agents) == 4
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        assert not any(term.values())
        assert all(trunc.values()) == (t == 4)
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


def test_pickle_and_deepcopy_keep_parameters_and_state() -> None:
    env = flocking_v0.parallel_env(
        n_robots=12,
        scenario="fig9",
        frame="random",
        sensing_radius=2.5,
        reward_weights={"safety": 3.0},
        max_cycles=50,
    )
    env.reset(seed=3)
    env.step({a: np.full(2, 0.5) for a in env.agents})
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert clone.unwrapped.params == env.unwrapped.params
        np.testing.assert_array_equal(clone.unwrapped.positions, env.unwrapped.positions)
        acts = {a: np.full(2, -0.3) for a in env.agents}
        _o1, r1, *_ = clone.step(acts)
        _o2, r2, *_ = copy.deepcopy(env).step(acts)
        assert r1 == r2


def test_infos_report_every_reward_term_and_they_sum_to_the_reward() -> None:
    env = flocking_v0.parallel_env(n_robots=30, scenario="fig7")
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    from swarm_env.rewards import TERMS

    for a in env.agents:
        assert set(TERMS) <= set(infos[a])
        assert rewards[a] == pytest.approx(sum(infos[a][t] for t in TERMS))


def test_state_has_positions_and_matches_state_space() -> None:
    env = flocking_v0.parallel_env(n_robots=7, scenario="fig9")
    env.reset(seed=0)
    s = env.state()
    assert s.shape == env.state_space.shape and s.dtype == np.float32
    np.testing.assert_allclose(s[:14], env.unwrapped.positions.ravel(), atol=1e-5)


def test_distance_matrix_reward_agrees_with_the_metric_and_is_zero_on_a_lattice() -> None:
    from swarm_env import metrics

    # A perfect triangular lattice patch of side d_u: every interior robot scores 0.
    ii, jj = np.meshgrid(np.arange(8), np.arange(8))
    lattice = np.column_stack([ii.ravel() + 0.5 * (jj.ravel() % 2), jj.ravel() * np.sqrt(3) / 2])
    env = flocking_v0.parallel_env(n_robots=len(lattice), scenario="open")
    env.reset(options={"positions": lattice})
    _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    reward = -np.array([infos[a]["distance_matrix"] for a in env.agents])
    errors = metrics.triangle_errors(lattice, env.unwrapped.params.sensing_radius)
    np.testing.assert_allclose(reward, np.minimum(errors, 3.0), atol=1e-9)
    assert np.allclose(errors, 0.0, atol=1e-12)
    # A jittered swarm: the reward's triangle is the metric's (errors below the cap).
    rng = np.random.default_rng(0)
    jittered = lattice + rng.normal(0, 0.05, lattice.shape)
    env.reset(options={"positions": jittered})
    _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    reward = -np.array([infos[a]["distance_matrix"] for a in env.agents])
    errors = metrics.triangle_errors(jittered, env.unwrapped.params.sensing_radius)
    assert errors.max() < 1.0 and errors.max() > 1e-3
    np.testing.assert_allclose(reward, errors, rtol=1e-9)


def test_render_view_grows_to_show_robots_that_left_the_scenario_area() -> None:
    env = flocking_v0.parallel_env(n_robots=3, scenario="fig7", render_mode="rgb_array")
    x0, x1, y0, y1 = env.unwrapped.params.scenario.bounds
    far = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, y1 + 50.0]])
    env.reset(options={"positions": far})
    bx0, bx1, by0, by1 = env.unwrapped.render_spec().bounds
    assert by1 >= y1 + 50 and by0 <= y0 and bx0 <= x0 and bx1 >= x1
    env.reset(options={"positions": np.vstack([far[:2], [0.0, 2.0]])})
    assert env.unwrapped.render_spec().bounds == (x0, x1, y0, y1)


def test_world_move_changes_nothing_and_is_what_step_does() -> None:
    env = flocking_v0.parallel_env(n_robots=30, scenario="fig9", max_cycles=100)
    env.reset(seed=3)
    world = env.unwrapped.world
    rng = np.random.default_rng(0)
    for _ in range(40):  # the patrolling obstacle moves meanwhile
        actions = rng.uniform(-1, 1, (30, 2))
        before = world.positions.copy()
        world.field.update(world.t + 1)
        start, end, contacts = world.move(world.to_world(actions))
        np.testing.assert_array_equal(world.positions, before)  # move() changes nothing
        result = world.step(actions)
        np.testing.assert_array_equal(result.contacts, contacts)
        np.testing.assert_array_equal(world.positions, end)
        np.testing.assert_array_equal(world.last_displacement, end - start)


def test_reset_infos_carry_the_step_infos_keys_with_zero_terms() -> None:
    """Wrappers that read infos at reset (TorchRL, SuperSuit) see the keys of a step."""
    env = flocking_v0.parallel_env(n_robots=6, scenario="open", max_cycles=5)
    _, reset_infos = env.reset(seed=3)
    actions = {a: np.array([1.0, 0.0], dtype=np.float32) for a in env.agents}
    *_, step_infos = env.step(actions)
    assert set(reset_infos) == set(env.possible_agents)
    for agent in env.possible_agents:
        assert reset_infos[agent].keys() == step_infos[agent].keys()
        assert all(reset_infos[agent][k] == 0.0 for k in TERMS)
        assert reset_infos[agent]["contact"] is False
    assert reset_infos["robot_0"] is not reset_infos["robot_1"]  # one dict per agent


def test_the_infos_are_generated_from_the_reward_terms() -> None:
    """Each agent's infos hold every term of ``rewards.TERMS``, in order, then the contact
    flag; the builder writes them from the keys it is given, so a new term needs no edit."""
    from swarm_env.env import INFO_KEYS, _infos_builder

    assert (*TERMS, "contact") == INFO_KEYS
    env = flocking_v0.parallel_env(n_robots=3, max_cycles=2)
    _, infos = env.reset(seed=0)
    assert all(tuple(i) == INFO_KEYS for i in infos.values())
    _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all(tuple(i) == INFO_KEYS for i in infos.values())
    build = _infos_builder(("x", "new_term"))
    assert build(["r0", "r1"], [1, 2], [3.0, 4.0]) == {
        "r0": {"x": 1, "new_term": 3.0},
        "r1": {"x": 2, "new_term": 4.0},
    }
