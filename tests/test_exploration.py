"""Exploration shared by the robots of a world, and PPO started from a model's weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from shared import TINY_TRAIN as TINY
from stable_baselines3 import PPO
from stable_baselines3.common.distributions import DiagGaussianDistribution

from swarm_env.clitools import CommandError
from training.commands.train import main
from training.runs.config import ConfigError, load_config
from training.sb3.checkpoints import init_weights
from training.sb3.exploration import SharedNoiseGaussian, install_shared_exploration
from training.sb3.trainer import make_model, make_training_env


def noise(share: float, worlds: int, group: int, rows: int | None = None) -> np.ndarray:
    """Standardised samples (action - mean) / std of ``rows`` rows (default worlds*group),
    3 action components, from means and log stds that differ per row and component."""
    torch.manual_seed(0)
    n = rows if rows is not None else worlds * group
    mean = torch.linspace(-1, 1, n * 3).reshape(n, 3)
    log_std = torch.tensor([-1.0, 0.0, 0.5])
    dist = SharedNoiseGaussian(3, group, share).proba_distribution(mean, log_std)
    return ((dist.sample() - mean) / log_std.exp()).numpy()


def within_world_correlation(z: np.ndarray, group: int) -> float:
    """Mean correlation of two robots' noise in the same world, over worlds and components."""
    worlds = z.reshape(-1, group, z.shape[1])
    return float(np.mean([np.corrcoef(worlds[:, 0, c], worlds[:, 1, c])[0, 1] for c in range(3)]))


def test_full_share_gives_every_robot_of_a_world_the_same_noise() -> None:
    z = noise(1.0, worlds=4, group=5).reshape(4, 5, 3)
    assert np.allclose(z, z[:, :1, :], atol=1e-6)
    assert not np.allclose(z[0, 0], z[1, 0])  # worlds draw their own


def test_partial_share_correlates_the_robots_of_a_world_and_keeps_each_marginal() -> None:
    group = 4
    z = noise(0.8, worlds=20_000, group=group)
    assert np.std(z, axis=0) == pytest.approx(np.ones(3), abs=0.02)
    assert np.mean(z, axis=0) == pytest.approx(np.zeros(3), abs=0.02)
    assert within_world_correlation(z, group) == pytest.approx(0.8, abs=0.02)
    # Robots of different worlds are not related.
    worlds = z.reshape(-1, group, 3)
    across = np.corrcoef(worlds[:-1, 0, 0], worlds[1:, 0, 0])[0, 1]
    assert abs(across) < 0.03


@pytest.mark.parametrize("share, rows", [(0.0, None), (0.8, 4 * 2_000 + 1)])
def test_no_share_or_a_batch_that_is_no_whole_number_of_worlds_draws_independently(
    share: float, rows: int | None
) -> None:
    z = noise(share, worlds=2_000, group=4, rows=rows)
    assert abs(within_world_correlation(z[: (len(z) // 4) * 4], 4)) < 0.05


def test_log_probability_and_entropy_are_the_diagonal_gaussians() -> None:
    mean = torch.randn(8, 2)
    log_std = torch.tensor([-0.5, 0.3])
    ours = SharedNoiseGaussian(2, 4, 0.8).proba_distribution(mean, log_std)
    sb3 = DiagGaussianDistribution(2).proba_distribution(mean, log_std)
    actions = ours.sample()
    assert torch.allclose(ours.log_prob(actions), sb3.log_prob(actions))
    assert torch.allclose(ours.entropy(), sb3.entropy())


def test_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="group"):
        SharedNoiseGaussian(2, 0, 0.5)
    with pytest.raises(ValueError, match="share"):
        SharedNoiseGaussian(2, 4, 1.5)


def tiny(*overrides: str) -> PPO:
    cfg = load_config(None, ["n_worlds=2", "env.n_robots=5", "ppo.n_steps=4", *overrides])
    venv = make_training_env(cfg, 0)
    try:
        model = make_model(cfg, venv)
        install_shared_exploration(model, cfg.params.n_robots, cfg.ppo.exploration_share)
        return model
    finally:
        venv.close()


def test_the_policy_samples_with_the_shared_noise_and_saves_as_sb3s(tmp_path: Path) -> None:
    model = tiny("ppo.exploration_share=1.0", "ppo.batch_size=8")
    assert isinstance(model.policy.action_dist, SharedNoiseGaussian)
    obs = torch.as_tensor(
        np.random.default_rng(0).normal(size=(10, model.observation_space.shape[0]))
    )
    with torch.no_grad():
        actions, _, _ = model.policy(obs.float())
        mean = model.policy.get_distribution(obs.float()).distribution.mean
    z = (actions - mean).reshape(2, 5, -1)
    assert torch.allclose(z, z[:, :1], atol=1e-6)  # one world, one noise
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    assert type(loaded.policy.action_dist) is DiagGaussianDistribution
    assert type(tiny("ppo.batch_size=8").policy.action_dist) is DiagGaussianDistribution


def test_config_refuses_shared_noise_out_of_range_in_random_frames_or_with_rllib() -> None:
    with pytest.raises(ConfigError, match="exploration_share"):
        load_config(None, ["ppo.exploration_share=1.2"])
    with pytest.raises(ConfigError, match='frame = "goal"'):
        load_config(None, ["ppo.exploration_share=0.5", "env.frame=random"])
    with pytest.raises(ConfigError, match="SB3 only"):
        load_config(None, ["backend=rllib", "ppo.exploration_share=0.5"])
    with pytest.raises(ConfigError, match="SB3 only"):
        load_config(None, ["backend=rllib", "init_from=runs/x"])


def test_init_path_puts_in_the_seed_and_takes_a_run_folders_model(tmp_path: Path) -> None:
    (tmp_path / "run_s3").mkdir()
    cfg = load_config(None, [f"init_from={tmp_path}/run_s{{seed}}", "seed=3"])
    assert cfg.init_path == tmp_path / "run_s3" / "model.zip"
    assert load_config(None, ["init_from=a/m_s{seed}.zip", "seed=2"]).init_path == Path(
        "a/m_s2.zip"
    )
    assert load_config(None, []).init_path is None


def test_init_weights_copies_the_policy_and_refuses_another_architecture(tmp_path: Path) -> None:
    source = tiny("ppo.batch_size=8", "seed=1")
    source.save(tmp_path / "source.zip")
    cfg = load_config(None, ["n_worlds=2", "env.n_robots=5", "ppo.n_steps=4", "ppo.batch_size=8"])
    venv = make_training_env(cfg, 0)
    try:
        target = make_model(cfg, venv)
        before = {k: v.clone() for k, v in target.policy.state_dict().items()}
        init_weights(target, tmp_path / "source.zip", venv)
        for key, value in source.policy.state_dict().items():
            assert torch.equal(target.policy.state_dict()[key], value), key
        assert any(not torch.equal(before[k], source.policy.state_dict()[k]) for k in before)
        other = make_model(
            load_config(
                None,
                [
                    "n_worlds=2",
                    "env.n_robots=5",
                    "ppo.n_steps=4",
                    "ppo.batch_size=8",
                    "ppo.net_arch=[8]",
                ],
            ),
            venv,
        )
        other.save(tmp_path / "other.zip")
        with pytest.raises(CommandError, match="architecture"):
            init_weights(target, tmp_path / "other.zip", venv)
        with pytest.raises(CommandError, match=r"init_from .*no such checkpoint"):
            init_weights(target, tmp_path / "missing.zip", venv)
    finally:
        venv.close()


def test_a_run_from_a_models_weights_skips_imitation_and_starts_from_them(tmp_path: Path) -> None:
    first = tmp_path / "first"
    assert main([*TINY, "--total-timesteps=256", f"--output-dir={first}"]) == 0
    source = PPO.load(first / "fig7_n4_s0" / "model.zip", device="cpu")
    out = tmp_path / "second"
    args = [
        *TINY,
        "--total-timesteps=256",
        f"--output-dir={out}",
        f"--set=init_from={first}/fig7_n4_s{{seed}}",
        "--set=pretrain.teacher=rules",
        "--set=pretrain.critic_timesteps=0",
        "--set=ppo.exploration_share=0.8",
        "--set=ppo.learning_rate=1e-12",  # a step too small to move the weights visibly
    ]
    assert main(args) == 0
    trained = PPO.load(out / "fig7_n4_s0" / "model.zip", device="cpu")
    for key, value in source.policy.state_dict().items():
        assert torch.allclose(trained.policy.state_dict()[key], value, atol=1e-6), key
    # No DAgger round was logged (each logs pretrain/round).
    events = list((out / "fig7_n4_s0" / "tb").rglob("events.out.tfevents.*"))
    assert events and not any(b"pretrain/round" in e.read_bytes() for e in events)
