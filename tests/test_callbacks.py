"""PaperMetricsCallback: the paper's measures in SB3's logs, checked on states known by hand.

A probe world: robots placed explicitly, a wall ahead along G, and a PPO policy whose action
is (1, 0) in the goal frame (weights zero, bias (1, 0), std e^-20), so every robot moves
0.1 d_u along G per step until the wall stops it. The episode (``MAX_CYCLES`` steps) fits in
one rollout, so the first log holds exactly one episode per world, whose final state is known.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from swarm_env import flocking_v0
from swarm_env.obstacles import Obstacle
from swarm_env.scenarios import Scenario
from training.sb3.callbacks import PAPER_KEYS, PAPER_METRICS, PaperMetricsCallback
from training.sb3.vec_env import FlockingVecEnv

MAX_CYCLES = 5
WALL = Obstacle(np.array([[-10.0, 5.0], [10.0, 5.0], [10.0, 6.0], [-10.0, 6.0]]))
# G = (0, 1); the goal line y = 4.5 lies between the start and the wall.
PROBE = Scenario(name="probe", obstacles=(WALL,), goal_offset=4.5)
KWARGS: dict[str, Any] = {
    "n_robots": 4,
    "scenario": PROBE,
    "max_cycles": MAX_CYCLES,
    "n_neighbors": 3,
    "n_lidar_rays": 4,
}
# World 0: a triangle with sides 1, 1 and 1.2 (A, B at y = 3.5, C at y = 4.3) and robot D
# far to the side, 0.2 d_u short of the wall. World 1: a rhombus of two equilateral
# triangles of side 1 (a piece of the paper's lattice), far from the wall.
H = math.sqrt(0.75)
STARTS = [
    np.array([[0.0, 3.5], [1.2, 3.5], [0.6, 4.3], [8.0, 4.8]]),
    np.array([[0.0, 0.0], [1.0, 0.0], [0.5, H], [-0.5, H]]),
]


class Capture(KVWriter):
    """Keeps every dump of the logger: (step, values)."""

    def __init__(self) -> None:
        self.dumps: list[tuple[int, dict[str, Any]]] = []

    def write(
        self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0
    ) -> None:
        self.dumps.append((step, dict(key_values)))

    def close(self) -> None:
        pass


def forward_ppo(venv: Any) -> PPO:
    """A PPO whose actions are (1, 0) up to noise of e^-20: straight along G."""
    n = venv.num_envs
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=MAX_CYCLES,
        batch_size=n * MAX_CYCLES,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={"log_std_init": -20.0},
    )
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.copy_(torch.tensor([1.0, 0.0]))
    return model


def train_one_rollout(callback: BaseCallback, n_worlds: int = 2) -> tuple[Any, Capture]:
    venv = FlockingVecEnv(n_worlds=n_worlds, **KWARGS)
    venv.set_options([{"positions": p} for p in STARTS[:n_worlds]])
    capture = Capture()
    model = forward_ppo(VecMonitor(venv))
    model.set_logger(Logger(None, [capture]))
    model.learn(total_timesteps=venv.num_envs * MAX_CYCLES, callback=callback)
    return venv, capture


def replay_metrics(w: int) -> dict[str, Any]:
    """World w's final metrics, from the PettingZoo env stepped with the same actions."""
    env = flocking_v0.parallel_env(**KWARGS)
    env.reset(seed=w, options={"positions": STARTS[w]})
    for _ in range(MAX_CYCLES):
        env.step({a: np.array([1.0, 0.0], dtype=np.float32) for a in env.agents})
    return env.unwrapped.metrics()


def expected_log(worlds: list[int]) -> dict[str, float]:
    """What the callback should log: each key's mean over the worlds' final metrics."""
    finals = [replay_metrics(w) for w in worlds]
    out = {
        f"paper/{k}": float(np.mean([m[name] for m in finals])) for k, name in PAPER_METRICS.items()
    }
    out["paper/final_one_swarm"] = float(np.mean([m["n_components"] == 1 for m in finals]))
    return out


def test_first_log_holds_the_final_state_of_each_world() -> None:
    venv, capture = train_one_rollout(PaperMetricsCallback())
    step, logged = capture.dumps[0]
    assert step == venv.num_envs * MAX_CYCLES
    assert set(PAPER_KEYS) <= set(logged)

    # By hand, for world 0 (the translation along G keeps every distance but D's):
    # DM error: A, B and C share the triangle, error (1.2 - 1)^2; D has no neighbour (NaN).
    # Neighbours at d_u: A 1, B 1, C 2, D 0. Swarms: the triangle and D. Min pair: 1.
    final0 = replay_metrics(0)
    assert final0["distance_matrix_error"] == pytest.approx(0.04, abs=1e-6)
    assert final0["mean_neighbors_at_du"] == 1.0
    assert final0["n_components"] == 2
    assert final0["min_pair_distance"] == pytest.approx(1.0, abs=1e-6)
    assert final0["arrival_fraction"] == 0.5  # C (4.3 -> 4.8) and D (at the wall) arrived
    assert final0["obstacle_contacts"] > 0  # D pushed at the wall
    # World 1: the lattice moved 0.5 along G, whole: neighbours 3, 2, 3, 2; one swarm.
    final1 = replay_metrics(1)
    assert final1["distance_matrix_error"] == pytest.approx(0.0, abs=1e-6)
    assert final1["mean_neighbors_at_du"] == 2.5
    assert final1["n_components"] == 1
    assert final1["goal_progress"] == pytest.approx(0.5, abs=1e-6)
    assert final1["arrival_fraction"] == 0.0
    assert final1["obstacle_contacts"] == 0

    want = expected_log([0, 1])
    for key in PAPER_KEYS:
        assert logged[key] == pytest.approx(want[key], abs=1e-6), key
    assert logged["paper/final_n_components"] == 1.5
    assert logged["paper/final_one_swarm"] == 0.5
    assert logged["paper/final_mean_neighbors_at_du"] == 1.75
    assert logged["paper/final_distance_matrix_error"] == pytest.approx(0.02, abs=1e-6)
    assert logged["paper/obstacle_contacts"] == final0["obstacle_contacts"] / 2


def test_n_worlds_scores_only_the_first_worlds_and_is_restored() -> None:
    # In a CallbackList, as swarm-env train passes its callbacks.
    venv, capture = train_one_rollout(CallbackList([PaperMetricsCallback(n_worlds=1)]))
    logged = capture.dumps[0][1]
    want = expected_log([0])
    for key in PAPER_KEYS:
        assert logged[key] == pytest.approx(want[key], abs=1e-6), key
    assert venv.metrics_worlds == 0  # the env is as it was once training ends


def test_a_log_without_an_episode_end_has_no_paper_keys() -> None:
    venv = FlockingVecEnv(n_worlds=1, **{**KWARGS, "max_cycles": 3 * MAX_CYCLES})
    venv.set_options({"positions": STARTS[0]})
    capture = Capture()
    model = forward_ppo(venv)
    model.set_logger(Logger(None, [capture]))
    model.learn(total_timesteps=4 * venv.num_envs * MAX_CYCLES, callback=PaperMetricsCallback())
    has_paper = [any(k.startswith("paper/") for k in values) for _, values in capture.dumps]
    # Episodes end at steps 15 (third rollout) only: that log alone holds the means.
    assert has_paper == [False, False, True, False]


def test_undefined_values_are_left_out_of_the_means() -> None:
    venv = FlockingVecEnv(n_worlds=1, **KWARGS)
    model = forward_ppo(venv)
    capture = Capture()
    model.set_logger(Logger(None, [capture]))
    callback = PaperMetricsCallback()
    callback.init_callback(model)
    base = {name: 1.0 for name in PAPER_METRICS.values()}
    callback.record_episode({**base, "distance_matrix_error": 0.5, "n_components": 1})
    callback.record_episode(
        {**base, "distance_matrix_error": math.nan, "min_pair_distance": math.inf}
    )
    callback.record_episode({**base, "distance_matrix_error": 0.25, "n_components": 3})
    model.logger.dump(0)
    logged = capture.dumps[0][1]
    assert logged["paper/final_distance_matrix_error"] == pytest.approx(0.375)
    assert logged["paper/final_min_pair_distance"] == 1.0
    assert logged["paper/final_n_components"] == pytest.approx(5 / 3)
    assert logged["paper/final_one_swarm"] == pytest.approx(2 / 3)  # n_components 1, 1, 3


def test_refuses_what_it_cannot_score() -> None:
    with pytest.raises(ValueError, match="n_worlds must be an int >= 1, got 0"):
        PaperMetricsCallback(n_worlds=0)
    venv = FlockingVecEnv(n_worlds=2, **KWARGS)
    with pytest.raises(ValueError, match=r"n_worlds=3\): the env has only 2 worlds"):
        forward_ppo(venv).learn(8, callback=PaperMetricsCallback(n_worlds=3))
    other = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    model = PPO("MlpPolicy", other, n_steps=8, batch_size=8, device="cpu")
    with pytest.raises(TypeError, match=r"needs a FlockingVecEnv .*got DummyVecEnv"):
        model.learn(8, callback=PaperMetricsCallback())
