"""Training end to end: config files, PPO runs, checkpoints, the SuperSuit route.

The command's run folders, resume branches, bad inputs and signals: test_train_cli.py.
"""

from __future__ import annotations

import glob
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from shared import TINY_TRAIN as TINY
from stable_baselines3 import PPO

from swarm_env import flocking_v0
from swarm_env.cli import main as cli_main
from swarm_env.rewards import TERMS
from training.commands.train import main
from training.runs.config import ConfigError, TrainConfig, load_config
from training.runs.folder import choose_run_dir
from training.sb3.supersuit_route import make_supersuit_vec_env
from training.sb3.trainer import train

# The training configs; configs/leaderboard.toml and configs/frontier.toml are leaderboard
# plans, not training configs (tests/test_leaderboard.py and test_frontier.py load them).
PLANS = ("leaderboard.toml", "frontier.toml")
CONFIGS = sorted(
    p
    for p in glob.glob(str(Path(__file__).resolve().parents[1] / "configs" / "*.toml"))
    if Path(p).name not in PLANS
)


def parameters(model: PPO) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def evaluate_episode(model: PPO, seed: int, **env_kwargs: object) -> dict:
    """One episode of the loaded model through the PettingZoo dict API; the final metrics."""
    env = flocking_v0.parallel_env(**env_kwargs)
    obs, _ = env.reset(seed=seed)
    steps = 0
    while env.agents:
        actions, _ = model.predict(np.stack([obs[a] for a in env.agents]), deterministic=True)
        obs, *_ = env.step(dict(zip(env.agents, actions, strict=True)))
        steps += 1
    out = env.metrics()
    out["steps"] = steps
    return out


def test_short_run_saves_loads_and_evaluates(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    args = [*TINY, "--total-timesteps=2000", "--checkpoint-every=1024", f"--output-dir={out}"]
    assert main(args) == 0
    run = out / "fig7_n4_s0"
    assert (run / "model.zip").is_file()
    # 2000 requested -> 8 rollouts of 256 = 2048; checkpoints every 1024 timesteps.
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
        "model_1024_steps.zip",
        "model_2048_steps.zip",
    ]
    cfg = load_config(run / "config.toml")
    assert cfg.total_timesteps == 2000 and cfg.env["n_robots"] == 4 and cfg.ppo.n_steps == 32

    model = PPO.load(run / "model.zip", device="cpu")
    assert model.num_timesteps == 2048
    metrics = evaluate_episode(model, seed=3, **cfg.env)
    assert metrics["steps"] == 40 and metrics["t"] == 40
    assert np.isfinite(metrics["distance_matrix_error"]) and np.isfinite(metrics["goal_progress"])

    # TensorBoard has each reward term's mean and SB3's episode return.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb" / "PPO_1"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {f"reward_terms/{name}" for name in TERMS} <= tags
    assert {"rollout/ep_rew_mean", "reward_terms/total", "train/value_loss"} <= tags
    assert len(acc.Scalars("reward_terms/goal_progress")) == 8  # one per rollout


def test_same_seed_same_parameters(tmp_path: Path) -> None:
    def run(seed: int, name: str) -> torch.Tensor:
        cfg = load_config(
            None,
            values={
                "env.n_robots": 4,
                "env.max_cycles": 20,
                "n_worlds": 2,
                "ppo.n_steps": 16,
                "ppo.batch_size": 32,
                "ppo.n_epochs": 2,
                "total_timesteps": 384,  # 3 rollouts, crossing an episode end
                "checkpoint_every": 0,
                "progress_bar": False,
                "seed": seed,
                "output_dir": str(tmp_path),
                "run_name": name,
            },
        )
        run_dir, _ = choose_run_dir(tmp_path / name, overwrite=False)
        return parameters(train(cfg, run_dir))

    a, b, c = run(7, "a"), run(7, "b"), run(8, "c")
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


# Each message names the file, the key and the value; the fragments are the parts that say so.
@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        (
            "totl_timesteps = 5\n",
            ("unknown key 'totl_timesteps'", "did you mean 'total_timesteps'"),
        ),
        ("[ppo]\nlearning_rat = 0.1\n", ("[ppo]", "unknown key 'learning_rat'", "'learning_rate'")),
        ("[env]\nn_robot = 3\n", ("[env]", "unknown key 'n_robot'", "'n_robots'")),
        ("seed = 'one'\n", ("seed must be an int >= 0", "got 'one'")),
        ("total_timesteps = 1.5e5\n", ("total_timesteps must be an int >= 1", "150000.0")),
        ("progress_bar = 1\n", ("progress_bar must be true or false", "got 1")),
        ("[ppo]\ngamma = 1.5\n", ("ppo.gamma must be", "1", "got 1.5")),
        ("[ppo]\nnet_arch = [64, 'x']\n", ("ppo.net_arch must be a list of ints", "'x'")),
        ("[env]\nscenario = 'fig8'\n", ("scenario must be", "'corridor'", "'fig8'")),
        ("[env]\nn_robots = 0\n", ("n_robots must be an int >= 1 and <= 1e+09, got 0",)),
        ("[env.reward_weights]\nsafty = 1.0\n", ("'safty'", "safety")),
        ("[env]\nrender_mode = 'human'\n", ("env.render_mode cannot be set",)),
        ("seed = \n", ("not valid TOML",)),
    ],
)
def test_bad_config_files_give_clear_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, fragments: tuple[str, ...]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    message = str(err.value)
    assert message.startswith(str(path)) and all(f in message for f in fragments), message
    assert cli_main(["train", "--config", str(path), "--print-config"]) == 2
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert err_lines == [f"swarm-env train: {message}"]


def test_missing_config_file_and_bad_override(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["train", "--config", "/nonexistent/x.toml"]) == 2
    assert "no such config file" in capsys.readouterr().err
    assert cli_main(["train", "--set", "seed", "--print-config"]) == 2
    assert "must look like key=value" in capsys.readouterr().err


def test_config_round_trips_through_toml(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = load_config(
        None,
        ["env.scenario=corridor", "env.reward_weights.safety=2.5", "ppo.learning_rate=1e-4"],
        {"output_dir": 'runs/with "quotes" and \\ backslash'},
    )
    assert cfg.env["scenario"] == "corridor" and cfg.env["reward_weights"] == {"safety": 2.5}
    assert TrainConfig.from_dict(__import__("tomllib").loads(cfg.to_toml())) == cfg
    assert main(["--set", "env.n_robots=7", "--seed", "4", "--print-config"]) == 0
    printed = capsys.readouterr().out
    assert "n_robots = 7" in printed and "seed = 4" in printed


@pytest.mark.parametrize("path", CONFIGS, ids=[Path(p).name for p in CONFIGS])
def test_example_configs_load(path: str) -> None:
    cfg = load_config(path)
    assert cfg.num_envs == cfg.n_worlds * cfg.params.n_robots


# ---- the SuperSuit route ----------------------------------------------------------------
SS_KWARGS: dict[str, Any] = {"n_robots": 4, "scenario": "fig7", "max_cycles": 10}


def test_supersuit_raw_route_faults_are_still_there() -> None:
    """If this fails, SuperSuit fixed a fault: update docs/training.md and the route."""
    venv = make_supersuit_vec_env(1, fixed=False, **SS_KWARGS)
    with pytest.raises(AttributeError, match="'ConcatVecEnv' object has no attribute 'seed'"):
        PPO("MlpPolicy", venv, seed=0, device="cpu")
    venv.reset()
    for _ in range(10):
        _, _, dones, infos = venv.step(np.zeros((4, 2), dtype=np.float32))
    assert dones.all()  # the time limit ends the episode ...
    assert all("terminal_observation" in i for i in infos)
    assert not any("TimeLimit.truncated" in i for i in infos)  # ... as if it were terminal


def test_supersuit_fixed_route_marks_truncation() -> None:
    venv = make_supersuit_vec_env(2, **SS_KWARGS)
    venv.seed(3)
    venv.reset()
    for t in range(1, 11):
        _, _, dones, infos = venv.step(np.zeros((8, 2), dtype=np.float32))
        assert dones.all() == (t == 10) and dones.any() == (t == 10)
    assert all(i["TimeLimit.truncated"] is True for i in infos)


def test_supersuit_fixed_route_seeded_ppo_is_deterministic() -> None:
    def run() -> torch.Tensor:
        venv = make_supersuit_vec_env(2, **SS_KWARGS)
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu")
        model.learn(512)
        assert model.num_timesteps == 512
        return parameters(model)

    torch.set_num_threads(1)
    assert torch.equal(run(), run())
