"""The robustness options of FlockingParams: obs_noise, action_noise, sensing_radius_spread,
failure_rate and failed_robots.

Each test would fail if its option were wrong: noise statistics against their σ, the
default bit for bit, seeded replays, the spread's bounds, failure counts against the
binomial, dead robots that stay put, vanished robots nobody senses, and PettingZoo's
battery in each mode.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from swarm_env import flocking_v0
from swarm_env.obstacles import Obstacle
from swarm_env.params import FlockingParams
from swarm_env.scenarios import Scenario
from swarm_env.sensing import nearest_neighbors
from training.sb3.vec_env import FlockingVecEnv

WALL = Obstacle(np.array([[-20.0, 5.0], [20.0, 5.0], [20.0, 6.0], [-20.0, 6.0]]))
PROBE = Scenario(name="probe", obstacles=(WALL,))  # G = (0, 1)
ALL_ON: dict[str, Any] = {
    "obs_noise": (0.05, 0.1),
    "action_noise": 0.2,
    "sensing_radius_spread": 0.4,
    "failure_rate": 0.02,
}


def line_positions(n: int, y: float = 3.0, gap: float = 1.1) -> np.ndarray:
    return np.stack([gap * np.arange(n) - gap * (n - 1) / 2, np.full(n, y)], axis=1)


def rollout(env: Any, seed: int, steps: int, action_seed: int = 0) -> list[Any]:
    """Observations, rewards, terminations and positions of a seeded random rollout."""
    out: list[Any] = []
    obs, _ = env.reset(seed=seed)
    out.append((obs, env.positions))
    rng = np.random.default_rng(action_seed)
    for _ in range(steps):
        if not env.agents:
            break
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, _, _ = env.step(acts)
        out.append((obs, rew, term, env.positions))
    return out


def same(a: Any, b: Any) -> bool:
    """Bit-exact equality of nested tuples/lists/dicts of arrays and numbers."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    return bool(a == b)


# ---- validation -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"obs_noise": -0.1}, "obs_noise"),
        ({"obs_noise": 1.5}, "obs_noise"),
        ({"obs_noise": (0.1,)}, "obs_noise"),
        ({"obs_noise": (0.1, 0.2, 0.3)}, "obs_noise"),
        ({"obs_noise": "0.1"}, "obs_noise"),
        ({"obs_noise": (0.1, 4.0)}, "obs_noise"),
        ({"obs_noise": (float("nan"), 0.1)}, "obs_noise"),
        ({"obs_noise": True}, "obs_noise"),
        ({"action_noise": -1}, "action_noise"),
        ({"action_noise": float("inf")}, "action_noise"),
        ({"sensing_radius_spread": 1.0}, "sensing_radius_spread"),
        ({"sensing_radius_spread": -0.1}, "sensing_radius_spread"),
        ({"failure_rate": 1.01}, "failure_rate"),
        ({"failure_rate": "0.1"}, "failure_rate"),
        ({"failed_robots": "explode"}, "failed_robots"),
    ],
)
def test_bad_values_raise_value_error_naming_the_option(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        flocking_v0.parallel_env(n_robots=3, **kwargs)


def test_obs_noise_takes_one_sigma_or_a_pair_and_replace_keeps_it() -> None:
    assert FlockingParams(obs_noise=0.1).obs_noise == (0.1, 0.1)
    pair: Any = np.array([0.1, 0.2])  # an array of two numbers is a pair too
    assert FlockingParams(obs_noise=pair).obs_noise == (0.1, 0.2)
    assert FlockingParams(obs_noise=(0, 0.3)).replace(n_robots=4).obs_noise == (0.0, 0.3)
    assert FlockingParams().robust_options == {}
    assert FlockingParams(**ALL_ON).robust_options.keys() == ALL_ON.keys()


# ---- the default, bit for bit -----------------------------------------------------------
@pytest.mark.parametrize(
    "config",
    [
        {"n_robots": 20, "scenario": "fig9", "activation": "asynchronous"},
        {"n_robots": 60, "scenario": "fig7", "frame": "random"},  # k-d tree path
    ],
)
def test_options_at_zero_are_the_default_bit_for_bit(config: dict) -> None:
    off = {
        "obs_noise": (0.0, 0.0),
        "action_noise": 0.0,
        "sensing_radius_spread": 0.0,
        "failure_rate": 0.0,
        "failed_robots": "vanish",
    }
    a = rollout(flocking_v0.parallel_env(**config), seed=5, steps=15)
    b = rollout(flocking_v0.parallel_env(**config, **off), seed=5, steps=15)
    assert same(a, b)


@pytest.mark.parametrize("n", [30, 80])  # dense and k-d tree
def test_masked_neighbour_search_matches_the_plain_one_and_brute_force(n: int) -> None:
    rng = np.random.default_rng(n)
    p = rng.uniform(0, 8, (n, 2))
    plain = nearest_neighbors(p, 6, 2.5)
    masked = nearest_neighbors(p, 6, np.full(n, 2.5), np.ones(n, dtype=bool))
    assert np.array_equal(plain.index, masked.index)
    assert np.array_equal(plain.distance, masked.distance)
    # Per-robot radii and a visibility mask against brute force.
    radii = rng.uniform(1.0, 3.0, n)
    visible = rng.random(n) < 0.6
    got = nearest_neighbors(p, 6, radii, visible)
    d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
    for i in range(n):
        ok = [j for j in np.argsort(d[i], kind="stable") if j != i and visible[j]]
        ok = [j for j in ok if d[i, j] <= radii[i]][:6]
        assert got.index[i, : len(ok)].tolist() == ok
        assert not got.valid[i, len(ok) :].any()


# ---- observation noise --------------------------------------------------------------------
def test_obs_noise_statistics_on_range_and_bearing_and_the_goal_stays_exact() -> None:
    sigma_r, sigma_b = 0.05, 0.1
    kw = dict(n_robots=8, scenario=PROBE, n_neighbors=4, n_lidar_rays=16)
    positions = line_positions(8)
    clean = flocking_v0.parallel_env(**kw)
    clean.reset(seed=0, options={"positions": positions})
    true = clean.world.observe()
    noisy = flocking_v0.parallel_env(**kw, obs_noise=(sigma_r, sigma_b))
    noisy.reset(seed=0, options={"positions": positions})
    lay = noisy.layout
    samples = np.stack([noisy.world.observe() for _ in range(400)])  # fresh noise each call
    # Goal direction and mask: exact.
    assert np.array_equal(samples[:, :, lay.goal], np.broadcast_to(true[:, lay.goal], (400, 8, 2)))
    mask = true[:, lay.neighbor_mask].astype(bool)
    assert np.array_equal(
        samples[:, :, lay.neighbor_mask], np.broadcast_to(true[:, lay.neighbor_mask], (400, 8, 4))
    )
    xy_t = true[:, lay.neighbors].reshape(8, 4, 2)[mask]
    xy_n = samples[:, :, lay.neighbors].reshape(400, 8, 4, 2)[:, mask]
    r_t, r_n = np.hypot(*xy_t.T), np.hypot(xy_n[..., 0], xy_n[..., 1])
    rel = r_n / r_t - 1.0  # r(1 + σ_r ε): relative error ~ N(0, σ_r²); ranges << SB: no clip
    assert abs(rel.mean()) < 0.003 and abs(rel.std() / sigma_r - 1) < 0.05
    turn = np.angle(
        np.exp(1j * (np.arctan2(xy_n[..., 1], xy_n[..., 0]) - np.arctan2(xy_t[:, 1], xy_t[:, 0])))
    )
    assert abs(turn.mean()) < 0.005 and abs(turn.std() / sigma_b - 1) < 0.05
    # Lidar: a ray that hits reads r(1 + σ_r ε) within [0, SB]; one that hits nothing reads SB.
    sb = noisy.params.sensing_radius
    lid_t, lid_n = true[:, lay.lidar], samples[:, :, lay.lidar]
    hit = lid_t < sb
    assert hit.sum() >= 8 and (~hit).sum() >= 8
    assert np.all(lid_n[:, ~hit] == sb)
    assert lid_n.min() >= 0 and lid_n.max() <= sb
    far = hit & (lid_t < 0.8 * sb)  # far from the clip at SB
    rel_l = lid_n[:, far] / lid_t[far] - 1.0
    assert abs(rel_l.mean()) < 0.003 and abs(rel_l.std() / sigma_r - 1) < 0.05


def test_rewards_and_neighbours_use_the_true_state_under_obs_noise() -> None:
    kw = dict(n_robots=20, scenario="fig9")
    a = rollout(flocking_v0.parallel_env(**kw), seed=2, steps=5)
    b = rollout(flocking_v0.parallel_env(**kw, obs_noise=0.2), seed=2, steps=5)
    # Same actions, same positions and rewards: the noise is in the observations only.
    for sa, sb in zip(a[1:], b[1:], strict=True):
        assert same(sa[1], sb[1]) and same(sa[3], sb[3])
    assert not same(a[1][0], b[1][0])


# ---- action noise -------------------------------------------------------------------------
def test_action_noise_statistics_in_units_of_max_step() -> None:
    sigma, n, steps = 0.2, 50, 60
    env = flocking_v0.parallel_env(n_robots=n, scenario="open", action_noise=sigma)
    env.reset(seed=3)
    moves = []
    for _ in range(steps):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
        moves.append(env.world.last_displacement / env.params.max_step)
    m = np.concatenate(moves)  # (steps·n, 2); the world frame is a rotation of the robot's
    assert np.all(np.hypot(m[:, 0], m[:, 1]) <= 1 + 1e-12)  # still capped at max_step
    assert np.all(abs(m.mean(axis=0)) < 0.02)
    assert np.all(abs(m.std(axis=0) / sigma - 1) < 0.05)
    clean = flocking_v0.parallel_env(n_robots=n, scenario="open")
    clean.reset(seed=3)
    clean.step({a: np.zeros(2, np.float32) for a in clean.agents})
    assert np.all(clean.world.last_displacement == 0)


# ---- seeded replays -------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["obstacle", "vanish"])
def test_seeded_replay_is_bit_exact_and_another_seed_differs(mode: str) -> None:
    kw = dict(n_robots=30, scenario="fig9", failed_robots=mode, **ALL_ON)
    a = rollout(flocking_v0.parallel_env(**kw), seed=7, steps=30)
    b = rollout(flocking_v0.parallel_env(**kw), seed=7, steps=30)
    c = rollout(flocking_v0.parallel_env(**kw), seed=8, steps=30)
    assert same(a, b)
    assert not same(a[5], c[5])


def test_vec_env_world_replays_the_parallel_env_with_failures_and_noise() -> None:
    kw = dict(n_robots=12, scenario="open", max_cycles=40, **{**ALL_ON, "failure_rate": 0.05})
    venv = FlockingVecEnv(n_worlds=2, seed=4, **kw)
    obs_v = venv.reset()
    env = flocking_v0.parallel_env(**kw)
    obs_p, _ = env.reset(seed=5)  # world 1
    rows = slice(12, 24)
    rng = np.random.default_rng(0)
    failures = 0
    for _ in range(39):
        acts = rng.uniform(-1, 1, (24, 2)).astype(np.float32)
        live = [a for a in env.agents]
        idx = [env._index[a] for a in live]
        assert np.array_equal(obs_v[rows][idx], np.stack([obs_p[a] for a in live]))
        assert not obs_v[rows][np.setdiff1d(np.arange(12), idx)].any()  # frozen zero rows
        obs_v, rew_v, done_v, info_v = venv.step(acts)
        obs_p, rew_p, term_p, _, _ = env.step({a: acts[12 + env._index[a]] for a in live})
        assert np.array_equal(venv.worlds[1].positions, env.positions)
        for a in live:
            i = 12 + env._index[a]
            assert rew_v[i] == np.float32(rew_p[a])
            assert done_v[i] == term_p[a]
            if term_p[a]:
                failures += 1
                assert info_v[i]["TimeLimit.truncated"] is False and info_v[i]["failed"]
                assert np.array_equal(info_v[i]["terminal_observation"], obs_p[a])
                assert not obs_v[i].any()
        assert np.array_equal(info_v[0]["alive"][rows], venv.worlds[1].alive)
        dead = ~venv.worlds[1].alive
        assert not rew_v[rows][
            dead & ~np.isin(np.arange(12), [env._index[a] for a in live if term_p[a]])
        ].any()
        if not env.agents:
            break
    assert failures > 0


# ---- sensing radius spread --------------------------------------------------------------
def test_sensing_radius_spread_bounds_and_per_robot_limits() -> None:
    s, n = 0.5, 400
    env = flocking_v0.parallel_env(n_robots=n, scenario="fig7", sensing_radius_spread=s)
    obs, _ = env.reset(seed=1)
    sb = env.params.sensing_radius
    radii = env.world.sensing_radii
    assert radii is not None and radii.shape == (n,)
    assert radii.min() >= sb * (1 - s) and radii.max() <= sb * (1 + s)
    # Uniform: its quartiles near the theory's, both ends reached.
    q = np.quantile(radii, [0.25, 0.5, 0.75])
    assert np.allclose(q, sb * (1 + s * np.array([-0.5, 0.0, 0.5])), atol=0.15 * sb * s)
    assert radii.min() < sb * (1 - 0.95 * s) and radii.max() > sb * (1 + 0.95 * s)
    space = env.observation_space("robot_0")
    assert space.high[env.layout.lidar][0] == np.float32(sb * (1 + s))
    for _ in range(5):
        assert all(space.contains(o) for o in obs.values())
        nb = env.world.neighbors
        assert nb is not None
        assert np.all(
            nb.distance[nb.valid] <= np.broadcast_to(radii[:, None], nb.valid.shape)[nb.valid]
        )
        lidar = np.stack(list(obs.values()))[:, env.layout.lidar]
        # No echo reads SB for every robot; an echo is within the robot's own reach.
        reach = np.minimum(radii, sb)[:, None].astype(np.float32)
        assert np.all(lidar <= np.float32(sb))
        assert np.all((lidar == np.float32(sb)) | (lidar <= reach))
        assert np.any(lidar < np.float32(sb))  # fig7: some robot sees a wall
        # Brute force: the robots within each one's own radius are exactly its neighbours
        # (K = 16 slots; count only robots with fewer than 16 within reach).
        d = np.hypot(*(env.positions[:, None] - env.positions[None]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        within = (d <= radii[:, None]).sum(axis=1)
        assert np.array_equal(nb.valid.sum(axis=1), np.minimum(within, 16))
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    # Redrawn at each reset, from the episode generator.
    env.reset(seed=2)
    assert not np.array_equal(np.asarray(env.world.sensing_radii), radii)
    env.reset(seed=1)
    assert np.array_equal(np.asarray(env.world.sensing_radii), radii)


def test_a_spread_of_sensing_radii_shows_no_obstacle_in_the_open_field() -> None:
    """A short-sighted robot reads "no echo" as every robot does (SB), so the rules see
    open ground: they never partition in the open field, at any spread."""
    from baselines import BEHAVIORS, LeeChongPolicy

    env = flocking_v0.parallel_env(
        n_robots=30, scenario="open", max_cycles=60, sensing_radius_spread=0.5
    )
    policy = LeeChongPolicy(env)
    obs, _ = env.reset(seed=3)
    sb = np.float32(env.params.sensing_radius)
    assert env.world.sensing_radii.min() < 0.8 * sb  # some robots see less than SB
    partition = BEHAVIORS.index("partition")
    while env.agents:
        batch = np.stack(list(obs.values()))
        assert np.all(batch[:, env.layout.lidar] == sb)
        obs, *_ = env.step(policy(obs))
        assert not np.any(policy.last_behavior == partition)


def test_observations_stay_inside_the_space_with_every_option_on() -> None:
    env = flocking_v0.parallel_env(
        n_robots=40, scenario="fig9", max_cycles=80, **{**ALL_ON, "obs_noise": (0.5, 1.0)}
    )
    obs, _ = env.reset(seed=0)
    space = env.observation_space("robot_0")
    while env.agents:
        assert all(space.contains(o) for o in obs.values())
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


# ---- failures -----------------------------------------------------------------------------
def test_failure_counts_follow_the_binomial() -> None:
    n, p, steps = 300, 0.02, 60
    env = flocking_v0.parallel_env(n_robots=n, scenario="open", failure_rate=p, max_cycles=steps)
    env.reset(seed=11)
    failures, exposed = 0, 0
    while env.agents:
        live = len(env.agents)
        _, _, term, _, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        failures += sum(term.values())
        exposed += live
        assert len(env.agents) == (live - sum(term.values()) if env.agents else 0)
    rate = failures / exposed
    se = np.sqrt(p * (1 - p) / exposed)
    assert abs(rate - p) < 4 * se
    assert env.metrics()["n_failed"] == failures == n - env.world.alive.sum()


def test_failure_rate_one_ends_the_episode_at_the_first_step() -> None:
    env = flocking_v0.parallel_env(n_robots=5, scenario="open", failure_rate=1.0)
    env.reset(seed=0)
    start = env.positions
    obs, _, term, trunc, _ = env.step({a: np.ones(2, np.float32) for a in env.agents})
    assert all(term.values()) and not any(trunc.values()) and len(obs) == 5
    assert env.agents == [] and np.array_equal(env.positions, start)  # they failed standing
    with pytest.raises(RuntimeError, match="every robot failed"):
        env.step({})
    assert env.metrics()["n_robots"] == 0


@pytest.mark.parametrize("mode", ["obstacle", "vanish"])
def test_dead_robots_never_move_and_are_sensed_only_as_obstacles(mode: str) -> None:
    n = 40
    env = flocking_v0.parallel_env(
        n_robots=n,
        scenario="fig9",
        failure_rate=0.03,
        failed_robots=mode,
        max_cycles=150,
        action_noise=0.3,  # a dead robot would move on noise alone
    )
    env.reset(seed=3)
    died_at: dict[int, np.ndarray] = {}
    seen_dead = 0
    rng = np.random.default_rng(1)
    while env.agents:
        before = set(env.agents)
        start = env.positions
        acts = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        obs, _, term, _, _ = env.step(acts)
        assert set(obs) == before and set(term) == before  # that step's dicts: all who acted
        for a, t in term.items():
            if t:
                i = env._index[a]
                died_at[i] = env.positions[i]
                assert np.array_equal(died_at[i], start[i])  # it failed standing
                assert a not in env.agents
        for i, p in died_at.items():
            assert np.array_equal(env.positions[i], p)  # bit for bit where it stopped
        nb = env.world.neighbors
        assert nb is not None
        dead = np.flatnonzero(~env.world.alive)
        live = env.world.alive
        seen_dead += int(np.isin(nb.index[live], dead).sum())
        m = env.metrics()
        assert m["n_robots"] == live.sum() and m["n_failed"] == len(dead)
    assert len(died_at) >= 10
    if mode == "obstacle":
        assert seen_dead > 0  # a dead robot still fills the others' neighbour slots
    else:
        assert seen_dead == 0  # vanished: nobody senses it


def test_actions_for_failed_agents_are_ignored_and_live_ones_required() -> None:
    kw = dict(n_robots=10, scenario="open", failure_rate=0.3)
    a, b = flocking_v0.parallel_env(**kw), flocking_v0.parallel_env(**kw)
    obs, _ = a.reset(seed=0)
    b.reset(seed=0)
    obs, *_ = a.step({x: np.zeros(2) for x in a.agents})
    b.step({x: np.zeros(2) for x in b.agents})
    gone = sorted(set(obs) - set(a.agents))
    assert gone  # the last observations still hold the robots that just failed
    a.step({x: np.ones(2) for x in obs})  # answering them all: the failed ones are ignored
    b.step({x: np.ones(2) for x in b.agents})
    assert np.array_equal(a.positions, b.positions)
    with pytest.raises(ValueError, match="missing"):
        a.step({x: np.zeros(2) for x in a.agents[1:]})
    with pytest.raises(ValueError, match="unknown"):
        a.step({**{x: np.zeros(2) for x in a.agents}, "robot_99": np.zeros(2)})


def test_torchrl_refuses_failures_and_accepts_noise() -> None:
    pytest.importorskip("torchrl")
    from training.torchrl.env import FlockingTorchRLEnv

    with pytest.raises(ValueError, match="failure_rate"):
        FlockingTorchRLEnv(n_worlds=1, n_robots=3, failure_rate=0.1)
    env = FlockingTorchRLEnv(n_worlds=1, n_robots=3, obs_noise=0.1, sensing_radius_spread=0.2)
    env.rollout(3)


# ---- PettingZoo's battery in each mode -----------------------------------------------------
BATTERY = [
    dict(n_robots=20, scenario="fig9", obs_noise=0.1, action_noise=0.2),
    dict(n_robots=20, scenario="fig7", sensing_radius_spread=0.5, frame="random"),
    dict(n_robots=20, scenario="fig9", failure_rate=0.05, failed_robots="obstacle"),
    dict(n_robots=20, scenario="corridor", failure_rate=0.05, failed_robots="vanish"),
    dict(n_robots=15, scenario="fig9", failed_robots="vanish", **{**ALL_ON, "failure_rate": 0.2}),
    dict(n_robots=60, scenario="fig7", failed_robots="vanish", **ALL_ON),  # k-d tree search
    dict(n_robots=2, scenario="open", **{**ALL_ON, "failure_rate": 0.05}),
]
BATTERY_IDS = ["noise", "spread", "obstacle", "vanish", "all", "all-kdtree", "all-n2"]


@pytest.mark.parametrize("config", BATTERY, ids=BATTERY_IDS)
def test_pettingzoo_battery(config: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(flocking_v0.parallel_env(max_cycles=60, **config), num_cycles=50)
        parallel_seed_test(lambda: flocking_v0.parallel_env(max_cycles=60, **config))
        api_test(flocking_v0.env(max_cycles=30, **config), num_cycles=20)


def test_a_robot_failing_in_the_last_step_is_terminated_not_also_truncated() -> None:
    env = flocking_v0.parallel_env(n_robots=40, scenario="open", max_cycles=1, failure_rate=0.5)
    obs, _ = env.reset(seed=0)
    _, _, terminations, truncations, _ = env.step(dict.fromkeys(obs, np.zeros(2)))
    failed = [a for a, t in terminations.items() if t]
    assert 0 < len(failed) < 40  # both kinds of robot end in this step
    for a in obs:
        assert terminations[a] != truncations[a]  # each ends one way: failure or time
    assert not env.agents


def test_an_episode_with_failures_is_filmed_with_each_robot_keeping_its_colour() -> None:
    from baselines import LeeChongPolicy
    from swarm_env.episode import run_episode

    rec, frames = run_episode(
        {"n_robots": 12, "scenario": "open", "max_cycles": 30, "failure_rate": 0.03},
        0,
        policy_factory=LeeChongPolicy,
        frame_every=5,
    )
    assert len(frames) == 7 and all(f.shape == frames[0].shape for f in frames)
    assert rec.n_components  # recorded to the end


def test_the_supersuit_route_refuses_failures_up_front() -> None:
    pytest.importorskip("supersuit")
    from training.sb3.supersuit_route import make_supersuit_vec_env

    with pytest.raises(ValueError, match="failure_rate > 0"):
        make_supersuit_vec_env(1, n_robots=5, scenario="open", failure_rate=0.01)


def test_the_commands_take_the_robustness_options(tmp_path) -> None:
    import argparse
    import json

    from swarm_env.cli import main as cli_main
    from swarm_env.clitools import CommandError, add_robustness_arguments, robustness_kwargs

    parser = argparse.ArgumentParser()
    add_robustness_arguments(parser)
    args = parser.parse_args(["--obs-noise", "0.1", "0.05", "--failed-robots", "vanish"])
    assert robustness_kwargs(args) == {"obs_noise": (0.1, 0.05), "failed_robots": "vanish"}
    assert robustness_kwargs(parser.parse_args(["--obs-noise", "0.2"])) == {"obs_noise": 0.2}
    assert robustness_kwargs(parser.parse_args([])) == {}
    with pytest.raises(CommandError, match="one or two values"):
        robustness_kwargs(parser.parse_args(["--obs-noise", "1", "2", "3"]))

    # swarm-env run passes them to the env and records them.
    out = tmp_path / "run"
    common = ["--scenario", "open", "--n-robots", "8", "--max-cycles", "20", "--video", "none"]
    assert cli_main(["run", *common, "--failure-rate", "0.05", "--out", str(out)]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["env"]["failure_rate"] == 0.05
    assert cli_main(["run", *common, "--failure-rate", "2", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()

    # swarm-env evaluate too: the same seed with actuation noise is another episode.
    runs = []
    for extra in ([], ["--action-noise", "0.5"]):
        folder = tmp_path / f"eval{len(runs)}"
        argv = ["evaluate", "--policies", "rules", "--scenarios", "open", "--n-robots", "8"]
        argv += ["--max-cycles", "20", "--seeds", "1", "--no-plots", "--no-progress"]
        assert cli_main([*argv, *extra, "--out", str(folder)]) == 0
        runs.append((folder / "episodes.csv").read_text())  # metrics only, no env keywords
    assert runs[0].splitlines()[0] == runs[1].splitlines()[0]  # the same columns
    assert runs[0] != runs[1]
