"""FlockingVecEnv against SB3's VecEnv contract, with probes whose observations are known.

The probe world has a wall 5 d_u ahead (along G) and robots placed explicitly; every robot
moves straight at it with the action (1, 0), so lidar ray 0 (along G in the goal frame)
reads ``3 - 0.1 t`` at step t: a step counter inside the observation, like the StepEnv of
SB3's tests/test_vec_envs.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecMonitor

from swarm_env import flocking_v0
from swarm_env.obstacles import Obstacle
from swarm_env.rewards import TERMS
from swarm_env.scenarios import Scenario
from training.sb3.vec_env import THREAD_VARIABLES, FlockingVecEnv

MAX_CYCLES = 5
WALL = Obstacle(np.array([[-10.0, 5.0], [10.0, 5.0], [10.0, 6.0], [-10.0, 6.0]]))
PROBE = Scenario(name="probe", obstacles=(WALL,))  # G = (0, 1); start square around 0
# Only goal progress counts, so moving 0.1 = max_step along G earns exactly 1 per step.
ONLY_PROGRESS = {
    "distance_matrix": 0.0,
    "goal_progress": 1.0,
    "obstacle_contact": 0.0,
    "safety": 0.0,
    "isolation": 0.0,
}
PROBE_KWARGS = {
    "n_robots": 2,
    "scenario": PROBE,
    "max_cycles": MAX_CYCLES,
    "n_neighbors": 2,
    "n_lidar_rays": 4,
    "reward_weights": ONLY_PROGRESS,
}
# World w's robots stand (3 - 0.5 w) d_u in front of the wall.
START_Y = [2.0, 2.5]


def probe_env(seed: int = 11) -> FlockingVecEnv:
    venv = FlockingVecEnv(n_worlds=2, seed=seed, **PROBE_KWARGS)
    venv.set_options([{"positions": np.array([[0.0, y], [1.0, y]])} for y in START_Y])
    return venv


def forward(venv: FlockingVecEnv) -> np.ndarray:
    actions = np.zeros((venv.num_envs, 2), dtype=np.float32)
    actions[:, 0] = 1.0  # along the robot's x axis, which is G in the goal frame
    return actions


def test_probe_auto_reset_exactly_at_max_cycles() -> None:
    venv = probe_env()
    lidar0 = venv.params.layout.lidar.start
    sb = venv.params.sensing_radius
    wall_range = np.repeat([5.0 - y for y in START_Y], 2)  # per sub-env, at t = 0

    obs = venv.reset()
    assert obs.shape == (4, venv.params.obs_dim)
    np.testing.assert_allclose(obs[:, lidar0], wall_range, atol=1e-5)
    fresh = FlockingVecEnv(n_worlds=2, seed=11, **PROBE_KWARGS).reset()  # no explicit starts

    prev = obs
    for t in range(1, MAX_CYCLES + 1):
        obs, rewards, dones, infos = venv.step(forward(venv))
        assert rewards.dtype == np.float32 and dones.dtype == np.bool_
        np.testing.assert_allclose(rewards, 1.0, atol=1e-6)
        # The goal is straight ahead in the goal frame, at every step.
        np.testing.assert_allclose(obs[:, :2], [[1.0, 0.0]] * 4, atol=1e-6)
        if t < MAX_CYCLES:
            assert not dones.any()
            assert all("terminal_observation" not in i for i in infos)
            assert all(not i.get("TimeLimit.truncated", False) for i in infos)
            np.testing.assert_allclose(obs[:, lidar0], wall_range - 0.1 * t, atol=1e-5)
            prev = obs
    # Step MAX_CYCLES: every robot of every world is done, as a time limit.
    assert dones.all()
    assert all(i["TimeLimit.truncated"] is True for i in infos)
    terminal = np.stack([i["terminal_observation"] for i in infos])
    np.testing.assert_allclose(terminal[:, lidar0], wall_range - 0.1 * MAX_CYCLES, atol=1e-5)
    np.testing.assert_allclose(terminal[:, lidar0], prev[:, lidar0] - 0.1, atol=1e-5)
    np.testing.assert_array_equal(terminal[:, : lidar0 - 1], prev[:, : lidar0 - 1])
    # The returned obs is the next episode's first: random starts from the seeded generator,
    # which explicit positions did not consume, so it equals a fresh reset with the seed.
    np.testing.assert_array_equal(obs, fresh)
    assert np.all(obs[:, lidar0] == np.float32(sb))  # the wall is out of sight again
    assert venv.get_attr("t") == [0, 0, 0, 0]

    # The next truncation comes exactly MAX_CYCLES steps later, not before.
    for t in range(1, MAX_CYCLES + 1):
        _, _, dones, infos = venv.step(forward(venv))
        assert dones.all() == (t == MAX_CYCLES) and dones.any() == (t == MAX_CYCLES)
    assert all(i["TimeLimit.truncated"] for i in infos)


def test_probe_sub_env_order_is_world_major() -> None:
    venv = probe_env()
    obs = venv.reset()
    lidar0 = venv.params.layout.lidar.start
    np.testing.assert_allclose(obs[:, lidar0], [3.0, 3.0, 2.5, 2.5], atol=1e-5)
    np.testing.assert_allclose(
        np.concatenate(venv.get_attr("positions", indices=[0, 2])),
        [[0.0, 2.0], [1.0, 2.0], [0.0, 2.5], [1.0, 2.5]],
    )


def test_vec_monitor_episode_return_and_length() -> None:
    venv = VecMonitor(probe_env())
    venv.reset()
    for _ in range(MAX_CYCLES):
        _, _, dones, infos = venv.step(forward(venv.unwrapped))  # type: ignore[arg-type]
    assert dones.all()
    for info in infos:
        assert info["episode"]["l"] == MAX_CYCLES
        assert info["episode"]["r"] == pytest.approx(float(MAX_CYCLES), abs=1e-4)


def rollout(venv: FlockingVecEnv, steps: int, action_seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(action_seed)
    out = [venv.reset()]
    for _ in range(steps):
        obs, rewards, _, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))
        out += [obs, rewards, *infos[0]["reward_terms"].values()]
    return out


def test_same_seed_same_stream_across_resets() -> None:
    kwargs = {"n_robots": 6, "scenario": "fig7", "max_cycles": 7}
    a = rollout(FlockingVecEnv(n_worlds=2, seed=5, **kwargs), 16, action_seed=1)
    b = rollout(FlockingVecEnv(n_worlds=2, seed=5, **kwargs), 16, action_seed=1)
    c = rollout(FlockingVecEnv(n_worlds=2, seed=6, **kwargs), 16, action_seed=1)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_seed_method_reseeds_next_reset() -> None:
    venv = FlockingVecEnv(n_worlds=3, n_robots=4, scenario="open", max_cycles=4)
    assert venv.seed(20) == [20] * 4 + [21] * 4 + [22] * 4
    first = venv.reset()
    venv.step(np.ones((venv.num_envs, 2)))
    again = venv.reset()  # no new seed: the generators go on, new starts
    assert not np.array_equal(first, again)
    venv.seed(20)
    np.testing.assert_array_equal(venv.reset(), first)
    # World 1 with seed 21 is what the PettingZoo env gives with reset(seed=21).
    env = flocking_v0.parallel_env(n_robots=4, scenario="open", max_cycles=4)
    obs, _ = env.reset(seed=21)
    np.testing.assert_array_equal(first[4:8], np.stack(list(obs.values())))


def test_reset_without_seed_continues_the_generator() -> None:
    """A second reset() is reproducible too, and equals the PettingZoo env's reset()."""
    kwargs = {"n_robots": 5, "scenario": "fig9", "max_cycles": 50}
    a = FlockingVecEnv(n_worlds=2, seed=9, **kwargs)
    b = FlockingVecEnv(n_worlds=2, seed=9, **kwargs)
    a.reset(), b.reset()
    second = a.reset()
    np.testing.assert_array_equal(second, b.reset())
    env = flocking_v0.parallel_env(**kwargs)
    env.reset(seed=10)
    obs, _ = env.reset()
    np.testing.assert_array_equal(second[5:], np.stack(list(obs.values())))


def test_unseeded_worlds_differ() -> None:
    venv = FlockingVecEnv(n_worlds=3, n_robots=5, scenario="open")
    venv.reset()
    p = venv.get_attr("positions", indices=[0, 5, 10])
    assert not np.array_equal(p[0], p[1]) and not np.array_equal(p[1], p[2])
    seeds = venv.seed(None)
    assert seeds[5] == seeds[0] + 1


@pytest.mark.parametrize(
    ("activation", "frame"), [("synchronous", "goal"), ("asynchronous", "random")]
)
def test_equivalent_to_parallel_env(activation: str, frame: str) -> None:
    """Same seed and actions give the same obs, rewards and terms as flocking_v0."""
    kwargs = {
        "n_robots": 8,
        "scenario": "fig7",
        "max_cycles": 6,
        "activation": activation,
        "frame": frame,
    }
    n_worlds, n, seed = 2, 8, 100
    venv = FlockingVecEnv(n_worlds=n_worlds, seed=seed, **kwargs)
    envs = [flocking_v0.parallel_env(**kwargs) for _ in range(n_worlds)]
    obs = venv.reset()
    for w, env in enumerate(envs):
        o, _ = env.reset(seed=seed + w)
        np.testing.assert_array_equal(obs[w * n : (w + 1) * n], np.stack(list(o.values())))

    rng = np.random.default_rng(0)
    for _ in range(15):  # two truncations and resets inside
        actions = rng.uniform(-1.2, 1.2, (venv.num_envs, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        for w, env in enumerate(envs):
            block = slice(w * n, (w + 1) * n)
            o, r, _, trunc, inf = env.step(dict(zip(env.agents, actions[block], strict=True)))
            agents = list(o)
            want_obs = np.stack(list(o.values()))
            if all(trunc.values()):
                assert dones[block].all()
                got_terminal = np.stack([i["terminal_observation"] for i in infos[block]])
                np.testing.assert_array_equal(got_terminal, want_obs)
                o, _ = env.reset()  # no seed: the generator goes on, as in the VecEnv
                want_obs = np.stack(list(o.values()))
            else:
                assert not dones[block].any()
            np.testing.assert_array_equal(obs[block], want_obs)
            np.testing.assert_array_equal(
                rewards[block], np.array([r[a] for a in agents], dtype=np.float32)
            )
            for name in TERMS:
                got = infos[0]["reward_terms"][name][block]
                np.testing.assert_array_equal(
                    got, np.array([inf[a][name] for a in agents], dtype=np.float32)
                )
            np.testing.assert_array_equal(
                infos[0]["contacts"][block], [inf[a]["contact"] for a in agents]
            )


def test_batch_types_and_spaces() -> None:
    """What SB3's check_env checks of an env, for the batch a VecEnv returns."""
    venv = FlockingVecEnv(n_worlds=2, seed=0, n_robots=7, scenario="corridor", max_cycles=3)
    assert venv.num_envs == 14
    space = venv.observation_space
    assert space.dtype == np.float32 and space.shape == (venv.params.obs_dim,)
    assert isinstance(venv.action_space, gym.spaces.Box) and venv.action_space.shape == (2,)
    assert np.all(venv.action_space.low == -1) and np.all(venv.action_space.high == 1)
    obs = venv.reset()
    assert obs.dtype == np.float32 and obs.shape == (14, venv.params.obs_dim)
    rng = np.random.default_rng(0)
    for _ in range(4):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (14, 2)).astype(np.float32))
        assert all(space.contains(o) for o in obs)
        assert rewards.shape == (14,) and rewards.dtype == np.float32
        assert dones.shape == (14,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == 14
        assert all(isinstance(i, dict) for i in infos)
        terms = infos[0]["reward_terms"]
        assert list(terms) == list(TERMS) and venv.reward_terms is terms
        np.testing.assert_allclose(sum(terms.values()), rewards, atol=1e-5)
    # SB3 accepts it as is, seeding included (PPO(seed=...) calls env.seed).
    model = PPO("MlpPolicy", venv, n_steps=4, batch_size=14, seed=0, device="cpu")
    assert model.n_envs == 14


def test_get_attr_set_attr_env_method() -> None:
    venv = FlockingVecEnv(n_worlds=3, seed=0, n_robots=4, scenario="open", max_cycles=10)
    assert venv.get_attr("render_mode") == [None] * 12
    venv.reset()
    for _ in range(3):
        venv.step(np.zeros((12, 2)))
    assert venv.get_attr("t", indices=[0, -1]) == [3, 3]

    # A robot's attribute is its world's: setting it on robot 0 sets it on robots 0..3.
    venv.set_attr("tag", "w0", indices=0)
    assert venv.get_attr("tag", indices=range(4)) == ["w0"] * 4
    assert not venv.has_attr("tag")  # worlds 1 and 2 do not have it
    venv.set_attr("tag", "all")
    assert venv.get_attr("tag") == ["all"] * 12

    calls: list[int] = []

    def probe_of(w: int) -> Callable[[], int]:
        def probe() -> int:
            calls.append(w)
            return w

        return probe

    for w in range(3):
        venv.set_attr("probe", probe_of(w), indices=4 * w)
    assert venv.env_method("probe") == [0] * 4 + [1] * 4 + [2] * 4
    assert calls == [0, 1, 2]  # once per world, not once per robot
    metrics = venv.env_method("metrics", indices=[0, 1, 4])
    assert metrics[0] is metrics[1] and metrics[0] is not metrics[2]
    assert metrics[2]["t"] == 3 and metrics[2]["n_robots"] == 4

    assert venv.env_is_wrapped(Monitor) == [False] * 12
    assert venv.env_is_wrapped(Monitor, indices=[1, 2]) == [False, False]
    with pytest.raises(IndexError, match="out of range"):
        venv.get_attr("t", indices=[12])


def test_invalid_actions_and_options_are_refused() -> None:
    venv = FlockingVecEnv(n_worlds=2, seed=0, n_robots=3, scenario="open")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((6, 2)))
    venv.reset()
    with pytest.raises(ValueError, match=r"shape \(num_envs, 2\) = \(6, 2\)"):
        venv.step(np.zeros((3, 2)))
    bad = np.zeros((6, 2))
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"sub-env 4 \(world 1, robot 1\)"):
        venv.step(bad)
    # One rule with FlockingEnv.reset: an unknown key is named (with the closest known one)
    # and ignored, never silent.
    with pytest.warns(UserWarning, match=r"unknown option\(s\) \['position'\] \(did you mean"):
        venv.set_options({"position": np.zeros((3, 2))})
    with pytest.raises(ValueError, match="options of world 1: options must be a dict"):
        venv.set_options([{}, [1, 2]])
    with pytest.raises(ValueError, match="list of 3"):
        venv.set_options([{}, {}, {}])
    with pytest.raises(ValueError, match="n_worlds"):
        FlockingVecEnv(n_worlds=0)
    with pytest.raises(ValueError, match="seed must be an int >= 0"):
        FlockingVecEnv(n_worlds=1, seed=-1)
    with pytest.raises(TypeError, match="unknown parameter"):
        FlockingVecEnv(n_worlds=1, n_robot=3)


def test_options_apply_to_the_next_reset_only() -> None:
    venv = FlockingVecEnv(n_worlds=1, seed=0, n_robots=2, scenario="open")
    start = np.array([[0.0, 0.0], [0.5, 0.0]])
    venv.set_options({"positions": start})
    venv.reset()
    np.testing.assert_array_equal(venv.get_attr("positions", indices=0)[0], start)
    venv.reset()
    assert not np.array_equal(venv.get_attr("positions", indices=0)[0], start)


def test_render_tiles_one_frame_per_world() -> None:
    venv = FlockingVecEnv(n_worlds=2, seed=0, n_robots=3, scenario="open", render_mode="rgb_array")
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0] is not None
    image = venv.render()
    assert image is not None and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[0] * image.shape[1] >= 2 * frames[0].shape[0] * frames[0].shape[1]


def test_importing_swarm_env_imports_no_torch() -> None:
    code = (
        "import sys, swarm_env, swarm_env.flocking_v0, training, training.runs.config; "
        "bad = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_too_many_worlds_are_refused_before_any_is_built(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each world fits, but n_worlds of them would not: refused at once, saying how much."""
    from swarm_env.params import MEMORY_LIMIT_ENV, FlockingParams

    one = FlockingParams(n_robots=1000, scenario="open").estimated_bytes
    monkeypatch.setenv(MEMORY_LIMIT_ENV, str(10 * one))
    FlockingVecEnv(n_worlds=2, n_robots=1000, scenario="open")
    with pytest.raises(ValueError, match=r"n_worlds=1000 worlds of 1000 robots would need about"):
        FlockingVecEnv(n_worlds=1000, n_robots=1000, scenario="open")


# ---- scoring at episode ends ----------------------------------------------------------------
def test_final_metrics_score_the_last_state_and_change_nothing() -> None:
    """metrics_worlds=1: world 0's metrics at each episode end are those of the PettingZoo
    env's last state before its reset; everything the VecEnv returns is as with scoring off
    (asynchronous activation draws from the worlds' generators every step)."""
    kwargs = {"n_robots": 6, "scenario": "fig7", "max_cycles": 4, "activation": "asynchronous"}
    seed = 5
    scored = FlockingVecEnv(n_worlds=2, seed=seed, metrics_worlds=1, **kwargs)
    plain = FlockingVecEnv(n_worlds=2, seed=seed, **kwargs)
    env = flocking_v0.parallel_env(**kwargs)  # world 0
    np.testing.assert_array_equal(scored.reset(), plain.reset())
    env.reset(seed=seed)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(10):  # two episode ends
        actions = rng.uniform(-1, 1, (scored.num_envs, 2)).astype(np.float32)
        got, want = scored.step(actions), plain.step(actions)
        for a, b in zip(got[:3], want[:3], strict=True):
            np.testing.assert_array_equal(a, b)
        _, _, _, trunc, _ = env.step(dict(zip(env.agents, actions[:6], strict=True)))
        infos = got[3]
        assert "final_metrics" not in want[3][0]
        if all(trunc.values()):
            ends += 1
            assert list(infos[0]["final_metrics"]) == [0]  # world 1 is not scored
            np.testing.assert_equal(infos[0]["final_metrics"][0], env.unwrapped.metrics())
            assert scored.final_metrics is infos[0]["final_metrics"]
            assert infos[0]["final_metrics"][0]["t"] == 4
            env.reset()
        else:
            assert "final_metrics" not in infos[0] and scored.final_metrics == {}
    assert ends == 2


def test_metrics_worlds_is_checked() -> None:
    venv = FlockingVecEnv(n_worlds=2, n_robots=3, scenario="open")
    venv.metrics_worlds = 2
    bads: tuple[Any, ...] = (-1, 3, 1.5, True)
    for bad in bads:
        with pytest.raises(ValueError, match="metrics_worlds must be an int >= 0 and <= 2"):
            venv.metrics_worlds = bad
        with pytest.raises(ValueError, match="metrics_worlds must be an int"):
            FlockingVecEnv(n_worlds=2, n_robots=3, scenario="open", metrics_worlds=bad)
    assert venv.metrics_worlds == 2


# ---- torch's threads --------------------------------------------------------------------------
@pytest.fixture
def torch_threads() -> Iterator[int]:
    """torch's thread count before the test, restored after it; yields torch's default count
    as FlockingVecEnv judges it (the inter-op pool's)."""
    before = torch.get_num_threads()
    yield torch.get_num_interop_threads()
    torch.set_num_threads(before)


def make_small(**kwargs: Any) -> FlockingVecEnv:
    return FlockingVecEnv(n_worlds=1, n_robots=3, scenario="open", **kwargs)


def test_threads_at_torch_default_become_one(
    torch_threads: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    if torch_threads == 1:
        pytest.skip("torch's default here is already one thread")
    for name in THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    torch.set_num_threads(torch_threads)  # as torch starts
    make_small()
    assert torch.get_num_threads() == 1


def test_threads_the_process_chose_are_left_alone(
    torch_threads: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    torch.set_num_threads(torch_threads + 1)  # torch.set_num_threads by the user
    make_small()
    assert torch.get_num_threads() == torch_threads + 1
    torch.set_num_threads(torch_threads)  # the default count, but chosen by the environment
    for name in THREAD_VARIABLES:
        with monkeypatch.context() as m:
            m.setenv(name, str(torch_threads))
            make_small()
            assert torch.get_num_threads() == torch_threads
    make_small(torch_threads=None)  # opted out
    assert torch.get_num_threads() == torch_threads
    make_small(torch_threads=3)  # explicit
    assert torch.get_num_threads() == 3


def test_bad_torch_threads_are_refused_and_change_nothing(torch_threads: int) -> None:
    torch.set_num_threads(torch_threads + 1)
    bads: tuple[Any, ...] = (0, -1, 1.5, True, "one", "AUTO")
    for bad in bads:
        with pytest.raises(ValueError, match=r"torch_threads must be an int >= 1 \(or 'auto'"):
            make_small(torch_threads=bad)
    assert torch.get_num_threads() == torch_threads + 1


def test_a_fresh_script_gets_one_thread() -> None:
    """The trap itself: a script that never touches torch's threads, run as a user runs it."""
    code = (
        "import torch; before = torch.get_num_threads(); "
        "from training.sb3.vec_env import FlockingVecEnv; "
        "FlockingVecEnv(n_worlds=1, n_robots=3, scenario='open'); "
        "print(before, torch.get_num_threads())"
    )
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env
    )
    before, after = map(int, out.stdout.split())
    if before == 1:
        pytest.skip("torch's default here is already one thread")
    assert after == 1


def test_reset_infos_carry_the_step_infos_keys_with_zero_terms() -> None:
    """``reset_infos[0]`` holds the batch keys of a step's ``infos[0]``: zeros, no contact."""
    venv = FlockingVecEnv(n_worlds=2, seed=5, **PROBE_KWARGS)
    venv.reset()
    first = venv.reset_infos[0]
    assert set(first) == {"reward_terms", "contacts"}
    assert tuple(first["reward_terms"]) == TERMS
    for values in first["reward_terms"].values():
        assert values.shape == (venv.num_envs,) and not values.any()
    assert first["contacts"].shape == (venv.num_envs,) and not first["contacts"].any()
    assert first["reward_terms"] is venv.reward_terms
    assert all(info == {} for info in venv.reset_infos[1:])
    _, _, _, infos = venv.step(np.ones((venv.num_envs, 2), dtype=np.float32))
    assert infos[0]["reward_terms"].keys() == first["reward_terms"].keys()
    assert infos[0]["reward_terms"]["goal_progress"].any()  # a step pays; the reset did not
