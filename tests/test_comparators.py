"""The classical comparators (baselines.comparators): the interface they share with
LeeChongPolicy, their invariances, their validation and behaviour that is wrong if the
code is wrong (hand-built observations, laid out as ``FlockingParams.layout``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import GoToGoalPolicy, OlfatiSaberPolicy, ReynoldsPolicy
from baselines.comparators import bump, phi, sigma_norm
from swarm_env import flocking_v0, metrics
from swarm_env.params import FlockingParams
from training.evaluation.specs import BUILTIN_POLICIES, policy_from_spec, policy_name

PARAMS = FlockingParams(scenario="open")
K, L, SB = PARAMS.n_neighbors, PARAMS.n_lidar_rays, PARAMS.sensing_radius
POLICIES = (OlfatiSaberPolicy, ReynoldsPolicy, GoToGoalPolicy)


def make_obs(
    others: list[tuple[float, float]],
    goal: tuple[float, float] = (1.0, 0.0),
    wall_ahead: float | None = None,
    params: FlockingParams = PARAMS,
) -> np.ndarray:
    """One robot's observation: neighbours at ``others`` (robot frame), goal ``goal``, and a
    straight wall x = ``wall_ahead`` in front of it (the lidar it would see), or none."""
    layout = params.layout
    obs = np.zeros(layout.size, dtype=np.float32)
    obs[layout.goal] = goal
    pts = np.array(others, dtype=float).reshape(-1, 2)
    order = np.argsort(np.hypot(pts[:, 0], pts[:, 1]), kind="stable")[: params.n_neighbors]
    pts = pts[order]
    slots = np.zeros((params.n_neighbors, 2))
    slots[: len(pts)] = pts
    obs[layout.neighbors] = slots.ravel()
    mask = np.zeros(params.n_neighbors)
    mask[: len(pts)] = 1.0
    obs[layout.neighbor_mask] = mask
    angles = 2 * np.pi * np.arange(params.n_lidar_rays) / params.n_lidar_rays
    ranges = np.full(params.n_lidar_rays, params.sensing_radius)
    if wall_ahead is not None:
        c = np.cos(angles)
        with np.errstate(divide="ignore"):
            along = np.where(c > 1e-9, wall_ahead / np.maximum(c, 1e-9), np.inf)
        ranges = np.minimum(ranges, along)
    obs[layout.lidar] = ranges
    return obs


def env_observations(scenario: str = "fig7", n: int = 30, seed: int = 3) -> tuple:
    env = flocking_v0.parallel_env(scenario=scenario, n_robots=n, max_cycles=50)
    obs, _ = env.reset(seed=seed)
    return env, obs


# ---- the interface --------------------------------------------------------------------------
@pytest.mark.parametrize("cls", POLICIES)
def test_dict_and_batch_paths_agree(cls: type) -> None:
    env, obs = env_observations()
    policy = cls(env)
    for _ in range(3):  # a few steps, so robots see each other and the obstacles
        actions = policy(obs)
        batch = policy.act(np.stack([obs[a] for a in obs]))
        assert list(actions) == list(obs)
        np.testing.assert_array_equal(np.stack(list(actions.values())), batch)
        assert batch.dtype == np.float32 and batch.shape == (len(obs), 2)
        assert (np.hypot(batch[:, 0], batch[:, 1]) <= 1 + 1e-6).all()
        obs, *_ = env.step(actions)
    assert policy({}) == {}


@pytest.mark.parametrize("cls", POLICIES)
def test_params_path_equals_env_path(cls: type) -> None:
    env, obs = env_observations()
    batch = np.stack(list(obs.values()))
    np.testing.assert_array_equal(cls(env).act(batch), cls(params=env.unwrapped.params).act(batch))


@pytest.mark.parametrize("cls", POLICIES)
def test_robot_order_permutation(cls: type) -> None:
    env, obs = env_observations("fig9", n=40)
    batch = np.stack(list(obs.values()))
    perm = np.random.default_rng(0).permutation(len(batch))
    policy = cls(env)
    np.testing.assert_array_equal(policy.act(batch)[perm], policy.act(batch[perm]))


@pytest.mark.parametrize("cls", POLICIES)
def test_neighbor_slot_permutation(cls: type) -> None:
    env, obs = env_observations(n=40)
    batch = np.stack(list(obs.values())).astype(np.float64)
    layout = env.unwrapped.params.layout
    k = env.unwrapped.params.n_neighbors
    perm = np.random.default_rng(1).permutation(k)
    slots = batch[:, layout.neighbors].reshape(len(batch), k, 2)[:, perm]
    shuffled = batch.copy()
    shuffled[:, layout.neighbors] = slots.reshape(len(batch), -1)
    shuffled[:, layout.neighbor_mask] = batch[:, layout.neighbor_mask][:, perm]
    policy = cls(env)
    np.testing.assert_allclose(policy.act(shuffled), policy.act(batch), atol=1e-6)


@pytest.mark.parametrize("cls", POLICIES)
def test_validation(cls: type) -> None:
    with pytest.raises(ValueError, match="needs an env or params="):
        cls()
    with pytest.raises(ValueError, match="env must be a swarm_env environment"):
        cls(object())
    with pytest.raises(ValueError, match="params must be a FlockingParams"):
        cls(params={"d_u": 1})
    policy = cls(params=PARAMS)
    with pytest.raises(ValueError, match=r"batch must have shape \(N, 82\)"):
        policy.act(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="batch must hold real numbers"):
        policy.act(np.zeros((2, PARAMS.obs_dim), dtype=complex))
    with pytest.raises(ValueError, match="one 1-D array per agent"):
        policy({"a": np.zeros(PARAMS.obs_dim), "b": np.zeros(3)})


@pytest.mark.parametrize(
    ("cls", "key", "value", "message"),
    [
        (OlfatiSaberPolicy, "kappa", 1.0, "kappa must be a finite number > 1"),
        (OlfatiSaberPolicy, "h_alpha", 1.0, "h_alpha must be"),
        (OlfatiSaberPolicy, "b", 1.0, "b must be"),
        (OlfatiSaberPolicy, "gain", -1.0, "gain must be"),
        (OlfatiSaberPolicy, "c1_beta", math.nan, "c1_beta must be"),
        (OlfatiSaberPolicy, "c1_alpa", 1.0, "c1_alpha"),  # unknown: names the closest
        (ReynoldsPolicy, "w_sep", -1.0, "w_sep must be"),
        (ReynoldsPolicy, "ahead_angle", 0.0, "ahead_angle must be"),
        (ReynoldsPolicy, "r_sep", True, "r_sep must be"),
        (ReynoldsPolicy, "weight", 1.0, "unknown parameter 'weight'"),
    ],
)
def test_parameter_validation(cls: type, key: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        cls(params=PARAMS, **{key: value})


def test_specs_registered() -> None:
    for spec, cls in (
        ("olfati-saber", OlfatiSaberPolicy),
        ("reynolds", ReynoldsPolicy),
        ("goal", GoToGoalPolicy),
    ):
        assert spec in BUILTIN_POLICIES and policy_name(spec) == spec
        env, _ = env_observations(n=5)
        assert isinstance(policy_from_spec(spec)(env), cls)


# ---- the paper's functions ------------------------------------------------------------------
def test_paper_functions() -> None:
    assert sigma_norm(0.0, 0.1) == 0.0
    np.testing.assert_allclose(sigma_norm(7.0, 0.1), (math.sqrt(5.9) - 1) / 0.1)
    np.testing.assert_allclose(bump([0.0, 0.1, 0.6, 1.0, 1.5], 0.2), [1, 1, 0.5, 0, 0], atol=1e-12)
    assert phi(0.0, 5.0, 5.0) == 0.0  # a = b: φ(0) = 0, so the α force vanishes at d
    assert phi(1.0, 5.0, 5.0) > 0 > phi(-1.0, 5.0, 5.0)


# ---- behaviour ------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [OlfatiSaberPolicy, ReynoldsPolicy])
def test_pair_pushes_apart_when_close(cls: type) -> None:
    # Goal term switched off so the pair term alone acts; the neighbour is along +y.
    kw = {"c1_gamma": 0.0} if cls is OlfatiSaberPolicy else {"w_goal": 0.0}
    policy = cls(params=PARAMS, **kw)
    close = policy.act(make_obs([(0.0, 0.6)])[None])[0]
    assert close[1] < -0.05 and abs(close[0]) < 1e-6


def test_olfati_pair_attracts_when_far_and_rests_at_d() -> None:
    # The α term alone: no γ, neither the direction nor the pull toward the robots in sight.
    policy = OlfatiSaberPolicy(params=PARAMS, c1_gamma=0.0, c1_centroid=0.0)
    far = policy.act(make_obs([(0.0, 1.1)])[None])[0]
    assert far[1] > 0.02 and abs(far[0]) < 1e-6
    at_d = policy.act(make_obs([(0.0, 1.0)])[None])[0]
    assert np.abs(at_d).max() < 1e-6
    # Beyond r = κ·d = 1.2 d_u there is no interaction.
    beyond = policy.act(make_obs([(0.0, 1.25)])[None])[0]
    assert np.abs(beyond).max() < 1e-6


def test_olfati_pull_toward_the_robots_in_sight_acts_at_the_rim_only() -> None:
    policy = OlfatiSaberPolicy(params=PARAMS, c1_gamma=0.0)
    assert (policy.c1_centroid, policy.pull_below) == (1.0, 3)
    # One robot beyond r (2.5 d_u ahead): no α force, γ's pull toward it. In the paper's
    # units the centroid is 2.5·7 = 17.5 away, so σ₁ of it has length 17.5/√(1 + 17.5²).
    alone = policy.act(make_obs([(2.5, 0.0)])[None])[0]
    expected = policy.gain * policy.c1_centroid * 17.5 / math.sqrt(1 + 17.5**2)
    np.testing.assert_allclose(alone, [expected, 0.0], atol=1e-6)
    # Inside a lattice (six robots at d_u all round) nothing pulls: 6 robots within r, even
    # with one more beyond r, which moves the centroid off the robot.
    ring = [(math.cos(k * math.pi / 3), math.sin(k * math.pi / 3)) for k in range(6)]
    alpha_only = OlfatiSaberPolicy(params=PARAMS, c1_gamma=0.0, c1_centroid=0.0)
    for seen in (ring, [*ring, (2.0, 0.0)]):
        np.testing.assert_allclose(
            policy.act(make_obs(seen)[None])[0], alpha_only.act(make_obs(seen)[None])[0], atol=1e-6
        )
    np.testing.assert_allclose(policy.act(make_obs(ring)[None])[0], 0.0, atol=1e-6)
    # A robot at the rim: two robots at d_u behind it (fewer than pull_below = 3 within
    # r) and two more beyond r: pulled toward the centroid of all four, behind it.
    rim = [(-1.0, 0.0), (-0.5, -math.sqrt(3) / 2), (-2.0, 0.0), (-1.5, -math.sqrt(3) / 2)]
    pulled = policy.act(make_obs(rim)[None])[0]
    alpha = OlfatiSaberPolicy(params=PARAMS, c1_gamma=0.0, c1_centroid=0.0)
    extra = pulled - alpha.act(make_obs(rim)[None])[0]
    centroid = np.mean(rim, axis=0) * 7.0
    toward = centroid / math.sqrt(1 + centroid @ centroid)
    np.testing.assert_allclose(extra, policy.gain * toward, atol=1e-6)
    # With three robots within r the rim robot is left alone.
    three = [*rim[:2], (0.5, -math.sqrt(3) / 2), (-2.0, 0.0)]
    np.testing.assert_allclose(
        policy.act(make_obs(three)[None])[0], alpha.act(make_obs(three)[None])[0], atol=1e-6
    )
    # pull_below counts robots, so it is a whole number.
    with pytest.raises(ValueError, match="pull_below must be a whole number"):
        OlfatiSaberPolicy(params=PARAMS, pull_below=2.5)


def test_olfati_open_field_from_the_scenario_start_is_one_swarm() -> None:
    # The done-when of issue 14, from the env's own random start (seed 101, the
    # leaderboard's first seed): one swarm with a low deviation energy. With γ a direction
    # alone (c1_centroid=0) the same episode ends as two swarms: a robot that starts
    # beyond r of everyone is never pulled in (docs/comparators.md).
    # With the light source at infinity (the goal at issue 14's time): a light source at a
    # point draws the far robot in by itself.
    kwargs = {"scenario": "open", "n_robots": 100, "max_cycles": 1000, "goal": "direction"}
    swarms = {}
    for c1 in (1.0, 0.0):
        env = flocking_v0.parallel_env(**kwargs)
        obs, _ = env.reset(seed=101)
        policy = OlfatiSaberPolicy(env, c1_centroid=c1)
        while env.agents:
            obs, *_ = env.step(policy(obs))
        m = env.unwrapped.metrics()
        swarms[c1] = m["n_components"]
        if c1:
            assert m["deviation_energy"] < 0.01
            assert m["relative_connectivity"] == 1.0
            assert m["distance_matrix_error"] < 0.05
    assert swarms == {1.0: 1, 0.0: 2}


def test_reynolds_cohesion_attracts_far_neighbour() -> None:
    policy = ReynoldsPolicy(params=PARAMS, w_goal=0.0)
    far = policy.act(make_obs([(2.5, 0.0)])[None])[0]
    assert far[0] > 0.1 and abs(far[1]) < 1e-6


def test_olfati_wall_pushes_back_and_beta_agent_is_the_projection() -> None:
    policy = OlfatiSaberPolicy(params=PARAMS)
    obs = make_obs([], wall_ahead=0.3)[None].astype(np.float64)
    points, agent = policy.beta_agents(obs)
    assert agent.sum() == 1  # one face, one β-agent: the foot of the perpendicular
    np.testing.assert_allclose(points[agent], [[0.3, 0.0]], atol=1e-6)
    action = policy.act(obs)[0]
    assert action[0] < 0  # pushed back from the wall despite the goal ahead
    free = policy.act(make_obs([], wall_ahead=3.0)[None])[0]
    np.testing.assert_allclose(free, [policy.gain * policy.c1_gamma, 0.0], atol=1e-6)


def test_reynolds_wall_ahead_turns_away() -> None:
    policy = ReynoldsPolicy(params=PARAMS)
    action = policy.act(make_obs([], wall_ahead=1.5)[None])[0]
    # Steers to the free ray nearest G (range > look_ahead = 2: 45° off G for a wall 1.5
    # ahead), not into the wall.
    assert math.degrees(math.atan2(abs(action[1]), action[0])) > 40
    np.testing.assert_allclose(np.hypot(*action), policy.w_goal, atol=1e-6)
    free = policy.act(make_obs([])[None])[0]
    np.testing.assert_allclose(free, [policy.w_goal, 0.0], atol=1e-6)


def test_goal_moves_along_g_in_any_frame() -> None:
    g = (math.cos(2.0), math.sin(2.0))
    action = GoToGoalPolicy(params=PARAMS).act(make_obs([(0.5, 0.0)], goal=g)[None])[0]
    np.testing.assert_allclose(action, g, atol=1e-6)
    # One common G (the light source at infinity), so every robot moves by the same step.
    env = flocking_v0.parallel_env(
        scenario="open", n_robots=10, max_cycles=20, frame="random", goal="direction"
    )
    obs, _ = env.reset(seed=0)
    start = env.unwrapped.world.positions.copy()
    policy = GoToGoalPolicy(env)
    for _ in range(20):
        obs, *_ = env.step(policy(obs))
    moved = env.unwrapped.world.positions - start
    np.testing.assert_allclose(moved, np.tile([0.0, 2.0], (10, 1)), atol=1e-6)


def test_olfati_open_field_forms_one_lattice() -> None:
    # A start in which every robot is within r = 1.2 d_u of another: a 6 x 6 grid at 0.8 d_u,
    # jittered. (From the scenario's random start a robot that begins beyond r of all the
    # others never feels them and travels alone: docs/comparators.md.)
    rng = np.random.default_rng(7)
    grid = np.stack(np.meshgrid(np.arange(6), np.arange(6)), axis=-1).reshape(-1, 2) * 0.8
    start = grid + rng.uniform(-0.1, 0.1, grid.shape)
    env = flocking_v0.parallel_env(scenario="open", n_robots=36, max_cycles=400)
    obs, _ = env.reset(seed=7, options={"positions": start})
    policy = OlfatiSaberPolicy(env)
    for _ in range(400):
        obs, *_ = env.step(policy(obs))
    pos = env.unwrapped.world.positions
    p = env.unwrapped.params
    assert metrics.n_components(pos, p.link_distance) == 1
    assert metrics.min_pair_distance(pos) > 0.8 * p.d_u
    # Lattice links (pairs within the link distance) are near d_u: their mean relative error
    # is within the tolerance δ of "at d_u" (0.1).
    assert metrics.link_length_error(pos, p.d_u) < p.du_tolerance
    m = env.unwrapped.metrics()
    assert m["distance_matrix_error"] < 0.1
    assert m["mean_neighbors_at_du"] > 3
    assert m["goal_progress"] > 15  # moving along G at about gain·c1γ = 0.75 of max_step


def test_tuned_specs() -> None:
    env, _ = env_observations(n=5)
    policy = policy_from_spec("olfati-saber:c1_gamma=2,kappa=1.3")(env)
    assert isinstance(policy, OlfatiSaberPolicy)
    assert (policy.c1_gamma, policy.kappa, policy.gain) == (2.0, 1.3, 0.25)
    assert policy_from_spec("reynolds:w_sep=3")(env).w_sep == 3.0
    assert policy_name("olfati-saber:c1_gamma=2,kappa=1.3") == "olfati-saber-c1_gamma-2_kappa-1.3"
    for bad, message in [
        ("olfati-saber:c1_gama=2", "did you mean 'c1_gamma'"),
        ("olfati-saber:c1_gamma", "give olfati-saber:KEY=VALUE"),
        ("reynolds:w_sep=x", "give reynolds:KEY=VALUE"),
        ("olfati-saber:kappa=0.5", "kappa must be"),
        ("goal:x=1", "unknown policy"),
    ]:
        with pytest.raises(ValueError, match=message):
            policy_from_spec(bad)


@pytest.mark.parametrize("cls", POLICIES)
def test_rotating_the_robot_frame_rotates_the_action(cls: type) -> None:
    # No frame but the robot's own: turn every vector of the observation by θ = 2πm/L (the
    # lidar then reads m rays further on) and the action turns by θ.
    env = flocking_v0.parallel_env(scenario="fig7", n_robots=40, max_cycles=50)
    # In front of the central obstacle, so that the lidar sees it.
    grid = np.stack(np.meshgrid(np.linspace(-5, 5, 10), np.linspace(5.5, 8.0, 4)), axis=-1)
    start = grid.reshape(-1, 2) + np.random.default_rng(2).uniform(-0.1, 0.1, (40, 2))
    obs, _ = env.reset(seed=0, options={"positions": start})
    params = env.unwrapped.params
    layout, k, n_rays = params.layout, params.n_neighbors, params.n_lidar_rays
    policy = cls(env)
    batch = np.stack(list(obs.values())).astype(np.float64)
    assert (batch[:, layout.lidar] < params.sensing_radius).any(axis=1).sum() > 10
    m = 5
    theta = 2 * math.pi * m / n_rays
    c, s = math.cos(theta), math.sin(theta)
    turn = np.array([[c, -s], [s, c]])
    turned = batch.copy()
    turned[:, layout.goal] = batch[:, layout.goal] @ turn.T
    slots = batch[:, layout.neighbors].reshape(len(batch), k, 2) @ turn.T
    turned[:, layout.neighbors] = slots.reshape(len(batch), -1)
    turned[:, layout.lidar] = np.roll(batch[:, layout.lidar], m, axis=1)
    np.testing.assert_allclose(policy.act(turned), policy.act(batch) @ turn.T, atol=1e-5)


@pytest.mark.parametrize("spec", ["olfati-saber", "reynolds", "goal", "olfati-saber:c1_gamma=2"])
def test_evaluate_command_runs_them(spec: str, tmp_path: pytest.TempPathFactory) -> None:
    from training.commands import evaluate as evaluate_cmd

    argv = ["--policies", spec, "--scenarios", "fig9", "--n-robots", "6", "--max-cycles", "5"]
    argv += ["--seeds", "0", "--resamples", "50", "--no-plots", "--no-progress"]
    assert evaluate_cmd.main([*argv, "--out", str(tmp_path)]) == 0
