"""Residual policies on the rule controller (training.sb3.residual): training side and
evaluation side act as ``cap(rules + scale * clip(r))``, and ``model:PATH`` of a residual run
acts as the rules plus its correction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from shared import TINY_TRAIN as TINY

from baselines import LeeChongPolicy
from swarm_env import flocking_v0
from training.commands.train import main
from training.evaluation.specs import policy_from_spec
from training.runs.config import ConfigError, load_config
from training.sb3.residual import ResidualActions, ResidualPolicy, compose
from training.sb3.trainer import make_training_env
from training.sb3.vec_env import FlockingVecEnv


def test_compose_adds_the_clipped_scaled_residual_and_caps_the_norm() -> None:
    base = np.array([[0.2, 0.0], [0.9, 0.0], [0.0, 0.0]])
    residual = np.array([[0.0, 0.0], [3.0, 0.0], [-0.5, 2.0]])
    out = compose(base, residual, 0.25)
    assert out.dtype == np.float32
    assert out[0] == pytest.approx([0.2, 0.0])  # no correction: the base
    assert out[1] == pytest.approx([1.0, 0.0])  # 0.9 + 0.25 (clipped from 3), capped at 1
    assert out[2] == pytest.approx([-0.125, 0.25])  # the residual clipped to [-1, 1]


def world_kwargs() -> dict:
    return dict(scenario="fig7", n_robots=6, max_cycles=30)


def test_a_zero_residual_steps_the_worlds_exactly_as_the_rules_do() -> None:
    raw = FlockingVecEnv(n_worlds=2, seed=3, torch_threads=None, **world_kwargs())
    rules = LeeChongPolicy(params=raw.params).act
    wrapped = ResidualActions(
        FlockingVecEnv(n_worlds=2, seed=3, torch_threads=None, **world_kwargs()), rules, 0.3
    )
    obs_raw, obs_res = raw.reset(), wrapped.reset()
    moved = 0.0
    for _ in range(40):  # past the 30-step truncation: the automatic reset is followed
        before = raw.worlds[0].positions.copy()
        obs_raw, rew_raw, done_raw, _ = raw.step(rules(obs_raw))
        obs_res, rew_res, done_res, _ = wrapped.step(np.zeros((raw.num_envs, 2)))
        np.testing.assert_array_equal(obs_res, obs_raw)
        np.testing.assert_array_equal(rew_res, rew_raw)
        np.testing.assert_array_equal(done_res, done_raw)
        moved = max(moved, float(np.abs(raw.worlds[0].positions - before).max()))
    assert moved > 0  # the rules moved the robots, so the test compares something


def test_a_residual_changes_the_step_by_its_scaled_amount() -> None:
    venv = FlockingVecEnv(n_worlds=1, seed=0, torch_threads=None, **world_kwargs())
    seen: list[np.ndarray] = []

    def zero_base(obs: np.ndarray) -> np.ndarray:
        seen.append(obs.copy())
        return np.zeros((len(obs), 2), np.float32)

    wrapped = ResidualActions(venv, zero_base, 0.5)
    obs = wrapped.reset()
    start = venv.worlds[0].positions.copy()
    wrapped.step(np.tile([[0.4, 0.0]], (venv.num_envs, 1)))
    np.testing.assert_array_equal(seen[0], obs)  # the base reads what the agent saw
    step = np.linalg.norm(venv.worlds[0].positions - start, axis=1)
    # 0.5 * 0.4 = 0.2 of max_step (the goal frame: x is along G, no obstacle in reach yet).
    assert step == pytest.approx(np.full(6, 0.2 * venv.params.max_step), rel=1e-5)


def test_the_wrapper_refuses_bad_use() -> None:
    venv = FlockingVecEnv(n_worlds=1, seed=0, torch_threads=None, **world_kwargs())
    rules = LeeChongPolicy(params=venv.params).act
    with pytest.raises(ValueError, match="scale"):
        ResidualActions(venv, rules, 0.0)
    wrapped = ResidualActions(venv, rules, 0.2)
    with pytest.raises(RuntimeError, match="before reset"):
        wrapped.step_async(np.zeros((6, 2)))
    wrapped.reset()
    with pytest.raises(ValueError, match=r"\(6, 2\)"):
        wrapped.step_async(np.zeros((5, 2)))


def test_the_config_checks_the_residual_table() -> None:
    cfg = load_config(None, ["residual.base=rules", "residual.scale=0.3"])
    res = cfg.residual
    assert (res.base, res.scale, res.reading) == ("rules", 0.3, "default")
    assert load_config(None, []).residual.base == ""  # off by default
    with pytest.raises(ConfigError, match=r"residual\.scale"):
        load_config(None, ["residual.base=rules", "residual.scale=0"])
    with pytest.raises(ConfigError, match=r"residual\.reading"):
        load_config(None, ["residual.base=rules", "residual.reading=nonsense"])
    with pytest.raises(ConfigError, match=r"residual\.base"):
        load_config(None, ["residual.base=olfati"])
    with pytest.raises(ConfigError, match="cannot be combined"):
        load_config(None, ["residual.base=rules", "pretrain.teacher=rules"])
    with pytest.raises(ConfigError, match="SB3 only"):
        load_config(None, ["backend=rllib", "residual.base=rules"])


def test_the_training_env_is_wrapped_only_for_a_residual_run() -> None:
    small = ["n_worlds=1", "env.n_robots=4", "ppo.batch_size=64"]
    plain = make_training_env(load_config(None, small), 0)
    res = make_training_env(load_config(None, [*small, "residual.base=rules"]), 0)
    try:
        assert isinstance(plain.venv, FlockingVecEnv)
        assert isinstance(res.venv, ResidualActions)
        assert isinstance(res.unwrapped, FlockingVecEnv)  # the callbacks still find the worlds
    finally:
        plain.close()
        res.close()


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A residual run of a few hundred timesteps, its critic warm-up included."""
    out = tmp_path_factory.mktemp("residual")
    code = main(
        [
            *TINY,
            f"--output-dir={out}",
            "--run-name=res",
            "--total-timesteps=512",
            "--set=residual.base=rules",
            "--set=residual.scale=0.5",
            "--set=residual.critic_timesteps=256",
            "--set=checkpoint_every=0",
        ]
    )
    assert code == 0
    return out / "res"


def test_a_residual_model_acts_as_the_rules_plus_its_correction(residual_run: Path) -> None:
    factory = policy_from_spec(f"model:{residual_run}")
    env = flocking_v0.parallel_env(scenario="fig7", n_robots=4)
    policy = factory(env)
    assert isinstance(policy, ResidualPolicy)
    assert policy.scale == 0.5
    obs, _ = env.reset(seed=5)
    actions = policy(obs)
    rules = LeeChongPolicy(env)(obs)
    learned = policy.learned(obs)
    for agent in obs:
        expected = compose(rules[agent][None], learned[agent][None], 0.5)[0]
        np.testing.assert_allclose(actions[agent], expected, rtol=1e-6)
    np.testing.assert_array_equal(
        policy.last_behavior, LeeChongPolicy(env).targets(np.stack(list(obs.values())))[1]
    )
    assert policy.behaviors == LeeChongPolicy.behaviors


def test_a_residual_model_with_a_zeroed_head_is_the_rules(residual_run: Path) -> None:
    factory = policy_from_spec(f"model:{residual_run}")
    env = flocking_v0.parallel_env(scenario="fig7", n_robots=4)
    policy = factory(env)
    head = policy.learned.model.policy.action_net
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
    rules = LeeChongPolicy(env)
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        ours, theirs = policy(obs), rules(obs)
        for agent in obs:
            np.testing.assert_allclose(ours[agent], theirs[agent], atol=1e-7)
        obs, *_ = env.step(ours)


def test_a_bad_residual_table_beside_a_model_is_refused(residual_run: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "model.zip").write_bytes((residual_run / "model.zip").read_bytes())
    text = (residual_run / "config.toml").read_text()
    (bad / "config.toml").write_text(text.replace('base = "rules"', 'base = "boids"'))
    with pytest.raises(ValueError, match=r"\[residual\]"):
        policy_from_spec(f"model:{bad}")


def test_a_bare_ppo_load_of_a_residual_model_refuses_to_act_alone(residual_run: Path) -> None:
    """The zip names ResidualMlpPolicy: PPO.load works, predict says how to load it right,
    and the spec loader (which adds the rules) acts."""
    from stable_baselines3 import PPO

    from training.sb3.residual import ResidualMlpPolicy

    model = PPO.load(str(residual_run / "model.zip"), device="cpu")
    assert type(model.policy) is ResidualMlpPolicy
    obs = np.zeros((3, *model.observation_space.shape), dtype=np.float32)
    with pytest.raises(RuntimeError, match=r"residual on the rule controller.*policy_from_spec"):
        model.predict(obs, deterministic=True)
    env = flocking_v0.parallel_env(scenario="fig7", n_robots=4)
    policy = policy_from_spec(f"model:{residual_run}")(env)
    obs_dict, _ = env.reset(seed=2)
    assert set(policy(obs_dict)) == set(obs_dict)


def test_a_plain_run_still_saves_mlp_policy(tmp_path: Path) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy

    out = tmp_path / "runs"
    argv = [*TINY, f"--output-dir={out}", "--run-name=plain", "--total-timesteps=128"]
    assert main([*argv, "--set=checkpoint_every=0"]) == 0
    model = PPO.load(str(out / "plain" / "model.zip"), device="cpu")
    assert type(model.policy) is ActorCriticPolicy


def test_a_model_zip_alone_carries_its_config_and_acts_as_trained(
    residual_run: Path, tmp_path: Path
) -> None:
    """The zip holds the run's config (model.swarm_env_config), so a model.zip copied
    without its config.toml still acts as the rules plus its correction, as does a
    checkpoint moved out of its run folder."""
    import shutil

    from training.runs.folder import embedded_config

    alone = tmp_path / "alone.zip"
    shutil.copy(residual_run / "model.zip", alone)
    assert embedded_config(alone)["residual"]["base"] == "rules"
    env = flocking_v0.parallel_env(scenario="fig7", n_robots=4)
    policy = policy_from_spec(str(alone))(env)
    assert isinstance(policy, ResidualPolicy) and policy.scale == 0.5
    assert embedded_config(tmp_path / "missing.zip") is None
    (tmp_path / "not_a_zip.zip").write_bytes(b"x")
    assert embedded_config(tmp_path / "not_a_zip.zip") is None
