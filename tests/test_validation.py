"""Every bad input gets a clear error naming what is wrong, and leaves the world unchanged."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from swarm_env import FlockingParams, RewardWeights, flocking_v0
from swarm_env.obstacles import Obstacle
from swarm_env.scenarios import Scenario


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(n_robots=0), "n_robots"),
        (dict(n_robots=2.5), "n_robots"),
        (dict(n_robots=True), "n_robots"),
        (dict(d_u=-1.0), "d_u"),
        (dict(d_u=float("nan")), "d_u"),
        (dict(sensing_radius=0), "sensing_radius"),
        (dict(d_v="far"), "d_v"),
        (dict(max_step=float("inf")), "max_step"),
        (dict(max_cycles=0), "max_cycles"),
        (dict(scenario="fig8"), "scenario"),
        (dict(scenario=3), "scenario"),
        (dict(activation="sometimes"), "activation"),
        (dict(activation_prob=0.0), "activation_prob"),
        (dict(activation_prob=1.5), "activation_prob"),
        (dict(frame="north"), "frame"),
        (dict(n_neighbors=1), "n_neighbors"),
        (dict(n_lidar_rays=2), "n_lidar_rays"),
        (dict(du_tolerance=0.7), "du_tolerance"),
        (dict(reward_weights={"speed": 1.0}), "reward_weights"),
        (dict(reward_weights={"safety": -1.0}), "safety"),
        (dict(reward_weights=[1, 2]), "reward_weights"),
        (dict(render_mode="ansi"), "render_mode"),
        (dict(safety_distance=-0.1), "safety_distance"),
    ],
)
def test_bad_parameter_raises_value_error_naming_it(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        flocking_v0.parallel_env(**kwargs)


def test_unknown_keyword_raises_type_error() -> None:
    with pytest.raises(TypeError, match="sensing_range"):
        flocking_v0.parallel_env(sensing_range=3.0)


def test_defaults_follow_the_paper_in_units_of_d_u() -> None:
    p = FlockingParams(d_u=2.0)
    assert p.sensing_radius == pytest.approx(7.0)  # SB = 3.5 d_u (§5)
    assert p.d_v == pytest.approx(2.4)  # d_v = 1.2 d_u (§5)
    assert p.d_r == pytest.approx(2.0 / np.sqrt(3))
    assert FlockingParams().reward_weights == RewardWeights()


def test_bad_scenarios_are_refused() -> None:
    with pytest.raises(ValueError, match="goal_dir"):
        Scenario("x", goal_dir=(0.0, 0.0))
    with pytest.raises(ValueError, match="goal_dir"):
        Scenario("x", goal_dir=(1j, 1.0))  # complex: would lose its imaginary part
    with pytest.raises(ValueError, match="start_center"):
        Scenario("x", start_center=(0.0, float("nan")))
    with pytest.raises(ValueError, match="start_area_per_robot"):
        Scenario("x", start_area_per_robot=True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="goal_offset"):
        Scenario("x", goal_offset=float("inf"))
    with pytest.raises(ValueError, match="bounds"):
        Scenario("x", bounds=(1.0, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="bounds"):
        Scenario("x", bounds=(0.0, 1.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="obstacles"):
        Scenario("x", obstacles=("square",))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        Obstacle(np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float))  # bow-tie


def make_env(**kw):
    env = flocking_v0.parallel_env(n_robots=4, scenario="fig7", **kw)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.array([np.nan, 0.0]), "robot_2.*not finite"),
        (np.array([np.inf, 0.0]), "robot_2.*not finite"),
        (np.zeros(3), "robot_2.*shape"),
        (np.zeros((2, 1)), "robot_2.*shape"),
        (np.array(["a", "b"]), "robot_2.*dtype"),
        (np.array([1 + 1j, 0]), "robot_2.*dtype"),
        (None, "robot_2"),
    ],
)
def test_bad_action_raises_naming_the_agent_and_leaves_world_unchanged(bad, match) -> None:
    env = make_env()
    p0, t0 = env.unwrapped.positions, env.unwrapped.t
    acts = {a: np.zeros(2) for a in env.agents}
    acts["robot_2"] = bad
    with pytest.raises(ValueError, match=match):
        env.step(acts)
    np.testing.assert_array_equal(env.unwrapped.positions, p0)
    assert env.unwrapped.t == t0


def test_missing_and_unknown_agents_are_named() -> None:
    env = make_env()
    acts = {a: np.zeros(2) for a in env.agents}
    del acts["robot_1"]
    with pytest.raises(ValueError, match="robot_1"):
        env.step(acts)
    acts["robot_1"] = np.zeros(2)
    acts["robot_9"] = np.zeros(2)
    with pytest.raises(ValueError, match="robot_9"):
        env.step(acts)
    with pytest.raises(ValueError, match="dict"):
        env.step([np.zeros(2)] * 4)  # type: ignore[arg-type]


def test_out_of_range_finite_actions_are_clipped_not_refused() -> None:
    env = make_env()
    env.step({a: np.array([100.0, -100.0]) for a in env.agents})
    assert env.unwrapped.t == 1


@pytest.mark.parametrize(
    ("positions", "match"),
    [
        (np.zeros((3, 2)), "shape"),
        (np.array([[0, 0], [1, 0], [2, 0], [np.nan, 0]]), "finite"),
        (np.array([[0, 0], [1, 0], [1, 0], [3, 0]]), "distinct"),
        (np.array([[0, 0], [1, 0], [2, 0], [0, 11]]), "outside obstacles"),
        ("here", "numeric"),
    ],
)
def test_bad_start_positions_are_refused(positions, match) -> None:
    env = flocking_v0.parallel_env(n_robots=4, scenario="fig7")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"positions": positions})


def test_unknown_reset_option_is_named_in_a_warning() -> None:
    env = flocking_v0.parallel_env(n_robots=4, scenario="open")
    with pytest.warns(UserWarning, match="posistions"):
        env.reset(options={"posistions": np.zeros((4, 2))})


def test_explicit_positions_are_used_exactly() -> None:
    env = flocking_v0.parallel_env(n_robots=3, scenario="open")
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]])
    env.reset(options={"positions": p})
    np.testing.assert_array_equal(env.unwrapped.positions, p)


def test_scenario_accepts_numpy_values_and_stores_python_floats() -> None:
    s = Scenario(
        "x",
        start_center=np.array([1, 2], dtype=np.int64),  # type: ignore[arg-type]
        goal_dir=(np.float32(0.0), np.float32(2.0)),  # type: ignore[arg-type]
        goal_offset=np.float32(4.0),
        start_area_per_robot=np.int64(2),
        min_start_spacing=np.float16(0.5),
        bounds=np.array([-1.0, 1.0, -2.0, 2.0]),  # type: ignore[arg-type]
    )
    assert s == Scenario("x", (), (1.0, 2.0), 2.0, (0.0, 1.0), 4.0, (-1.0, 1.0, -2.0, 2.0), 0.5)
    assert all(type(v) is float for v in (*s.start_center, *s.goal_dir, s.goal_offset))


# ---- the training config ---------------------------------------------------------------
def test_config_file_that_is_a_directory_or_not_utf8_is_one_line(tmp_path: Path) -> None:
    from training.runs.config import ConfigError, read_toml

    binary = tmp_path / "model.zip"
    binary.write_bytes(b"PK\x03\x04\xff\xfe\x00seed = 1\n")
    for path, what in ((tmp_path, "is a directory"), (binary, "not a UTF-8 text file")):
        with pytest.raises(ConfigError) as err:
            read_toml(path)
        message = str(err.value)
        assert message.startswith(f"{path}: {what}") and "\n" not in message


def test_train_config_accepts_numpy_scalars_and_writes_them_back() -> None:
    from training.runs.config import PPOConfig, TrainConfig

    cfg = TrainConfig(
        env={
            "n_robots": np.int64(5),
            "d_u": np.float32(1.5),
            "reward_weights": {"safety": np.float32(2)},
        },
        n_worlds=np.int32(2),
        seed=np.int64(3),
        total_timesteps=np.int64(1000),
        checkpoint_every=np.uint32(0),
        torch_threads=np.int8(1),
        log_interval=np.int64(2),
        verbose=np.int64(1),
        progress_bar=np.bool_(False),
        ppo=PPOConfig(
            n_steps=np.int64(64),
            batch_size=np.int32(64),
            n_epochs=np.int16(2),
            learning_rate=np.float32(0.5),
            gamma=np.float64(0.5),
            net_arch=(np.int64(32), 32),
        ),
    )
    assert cfg.env["n_robots"] == 5 and type(cfg.env["n_robots"]) is int
    assert type(cfg.env["reward_weights"]["safety"]) is float
    assert type(cfg.seed) is int and type(cfg.ppo.gamma) is float and cfg.ppo.net_arch == (32, 32)
    assert cfg.num_envs == 10
    assert TrainConfig.from_dict(tomllib.loads(cfg.to_toml())) == cfg


def test_train_config_refuses_a_run_that_cannot_fit_in_memory(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from swarm_env.params import MEMORY_LIMIT_ENV
    from training.runs.config import ConfigError, TrainConfig

    monkeypatch.setenv(MEMORY_LIMIT_ENV, "1e9")
    small = TrainConfig(env={"n_robots": 20}, n_worlds=8)
    assert small.estimated_bytes < 1e9
    with pytest.raises(ConfigError, match=r"n_worlds=64 worlds .* would need about .* GB"):
        TrainConfig(env={"n_robots": 1000}, n_worlds=64)
