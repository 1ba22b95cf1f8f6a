"""The attention policy learns; imitation of the rules and the critic warm-up do what they say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from baselines.lee_chong import LeeChongPolicy
from training.runs.config import TrainConfig, load_config
from training.sb3.imitation import (
    FreezeActor,
    TeacherRegulariser,
    actor_parameters,
    dagger,
    fit_actor,
    mean_actions,
)
from training.sb3.trainer import make_model, make_training_env
from training.sb3.vec_env import FlockingVecEnv

# Each robot sees the goal in its own random frame and is paid for moving along it: the
# policy must learn to read G from its observation and turn it into an action.
PROBE = [
    "policy=attention",
    "attention.embed_dim=16",
    "attention.n_heads=2",
    "n_worlds=4",
    "env.n_robots=4",
    "env.scenario=open",
    "env.frame=random",
    "env.max_cycles=50",
    "env.reward_weights.distance_matrix=0",
    "env.reward_weights.safety=0",
    "env.reward_weights.isolation=0",
    "env.reward_weights.obstacle_contact=0",
    "ppo.n_steps=64",
    "ppo.batch_size=256",
    "ppo.learning_rate=3e-3",
    "ppo.n_epochs=4",
]


def model_of(cfg: TrainConfig) -> PPO:
    torch.set_num_threads(1)
    venv = make_training_env(cfg, cfg.seed)
    return make_model(cfg, venv)


def goal_reward(model: PPO, cfg: TrainConfig) -> float:
    """Mean reward per robot and step of the deterministic policy in fresh worlds."""
    env = FlockingVecEnv(n_worlds=2, seed=99, **cfg.env)
    obs, total = env.reset(), 0.0
    for _ in range(20):
        actions, _ = model.predict(obs, deterministic=True)
        obs, rewards, _, _ = env.step(actions)
        total += float(rewards.mean())
    return total / 20


@pytest.mark.slow
def test_the_attention_policy_learns_to_follow_the_goal() -> None:
    cfg = load_config(None, PROBE)
    model = model_of(cfg)
    before = goal_reward(model, cfg)
    model.learn(8192)
    after = goal_reward(model, cfg)
    # 1.0 is full speed along G; an untrained policy's mean action is near zero.
    assert abs(before) < 0.1
    assert after > 0.6, f"goal reward {after:.3f} after 8k PPO steps"


def test_fit_actor_learns_a_set_function_of_the_neighbours() -> None:
    # Target: the unit vector toward the nearest robot, whatever slot it is in. The slots are
    # shuffled, so only a policy that reads them as a set (and finds the nearest) can fit it.
    cfg = load_config(None, [*PROBE[:3], "n_worlds=1", "env.n_robots=8", "ppo.batch_size=64"])
    model = model_of(cfg)
    venv = FlockingVecEnv(n_worlds=4, seed=3, **{**cfg.env, "scenario": "open"})
    rng = np.random.default_rng(0)
    obs = []
    o = venv.reset()
    for _ in range(60):
        o, *_ = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        obs.append(o)
    batch = np.concatenate(obs)
    k = venv.params.n_neighbors
    slots = batch[:, 2 : 2 + 2 * k].reshape(-1, k, 2)
    seen = batch[:, 2 + 2 * k] > 0.5
    batch, slots = batch[seen], slots[seen]
    nearest = slots[:, 0] / np.linalg.norm(slots[:, 0], axis=1, keepdims=True)
    for row in range(len(batch)):  # shuffle the occupied slots of each observation
        n_occ = int(batch[row, 2 + 2 * k : 2 + 3 * k].sum())
        order = rng.permutation(n_occ)
        batch[row, 2 : 2 + 2 * n_occ] = slots[row, order].reshape(-1)
    target = nearest.astype(np.float32)
    with torch.no_grad():
        start = float(
            (
                (mean_actions(model.policy, torch.as_tensor(batch)) - torch.as_tensor(target)) ** 2
            ).mean()
        )
    loss = fit_actor(
        model.policy, batch, target, epochs=30, batch_size=128, learning_rate=3e-3, rng=rng
    )
    assert loss < 0.25 * start, (start, loss)


TINY_IMITATION = [
    "policy=attention",
    "attention.embed_dim=8",
    "attention.n_heads=2",
    "n_worlds=2",
    "env.n_robots=6",
    "ppo.n_steps=8",
    "ppo.batch_size=48",
    "pretrain.teacher=rules",
    "pretrain.rounds=3",
    "pretrain.steps=10",
    "pretrain.epochs=3",
    "pretrain.batch_size=32",
    "pretrain.log_std=-2.0",
]


def test_dagger_fits_the_teacher_and_sets_the_exploration() -> None:
    cfg = load_config(None, [*TINY_IMITATION, "pretrain.epochs=20"])
    model = model_of(cfg)
    # Held-out states of the kind round 0 sees: a teacher rollout in four other worlds (one
    # world of six robots was too few: under the light-source goal and §4.3's objective the
    # error after / before was 1.05, 0.63 and 1.15 in the worlds of seeds 7, 8 and 9 alone,
    # and 0.81 over these four worlds).
    venv = FlockingVecEnv(n_worlds=4, seed=7, **cfg.env)
    rules = LeeChongPolicy(params=venv.params)
    seen, o = [], venv.reset()
    for _ in range(10):
        seen.append(o)
        o, *_ = venv.step(rules.act(o))
    obs = np.concatenate(seen)
    teacher = rules.act(obs)

    def error() -> float:
        with torch.no_grad():
            return float(
                ((mean_actions(model.policy, torch.as_tensor(obs)).numpy() - teacher) ** 2).mean()
            )

    before = error()
    rows = dagger(model, cfg)
    assert [r["round"] for r in rows] == [0.0, 1.0, 2.0]
    assert [r["teacher_probability"] for r in rows] == [1.0, 0.5, 0.25]
    # DAgger aggregates: every round adds steps * robots samples.
    assert [r["samples"] for r in rows] == [120.0, 240.0, 360.0]
    assert error() < 0.85 * before
    assert torch.allclose(model.policy.log_std, torch.full((2,), -2.0))


def test_dagger_stops_between_rounds_when_asked() -> None:
    cfg = load_config(None, TINY_IMITATION)
    rows = dagger(model_of(cfg), cfg, should_stop=lambda: True)
    assert len(rows) == 1


def test_freeze_actor_trains_only_the_critic_until_its_timestep() -> None:
    cfg = load_config(None, [*TINY_IMITATION, "pretrain.critic_timesteps=96"])
    model = model_of(cfg)
    actor = [p.detach().clone() for p in actor_parameters(model.policy)]
    critic = [p.detach().clone() for p in model.policy.value_net.parameters()]
    model.learn(96, callback=FreezeActor(96))  # exactly one rollout of 2 * 6 * 8
    assert all(torch.equal(a, p) for a, p in zip(actor, actor_parameters(model.policy)))
    assert not all(torch.equal(c, p) for c, p in zip(critic, model.policy.value_net.parameters()))
    assert all(p.requires_grad for p in actor_parameters(model.policy))  # released at the end
    model.learn(96, callback=FreezeActor(96), reset_num_timesteps=False)  # past: all train
    assert not all(torch.equal(a, p) for a, p in zip(actor, actor_parameters(model.policy)))


def test_the_teacher_regulariser_pulls_the_actor_to_the_teacher_after_each_update() -> None:
    """A constant teacher: after PPO with the regulariser the mean action is that constant on
    states never fitted; without it, PPO alone leaves it elsewhere. One fit per update once
    the actor is free (``after``), none before."""
    target = np.array([0.5, -0.25], np.float32)

    def teacher(obs: np.ndarray) -> np.ndarray:
        return np.broadcast_to(target, (len(obs), 2))

    cfg = load_config(None, TINY_IMITATION)
    fresh = FlockingVecEnv(n_worlds=1, seed=123, **cfg.env).reset()

    def distance(model: PPO) -> float:
        with torch.no_grad():
            mean = mean_actions(model.policy, torch.as_tensor(fresh)).numpy()
        return float(np.abs(mean - target).max())

    plain = model_of(cfg)
    plain.learn(192)  # two rollouts of 2 worlds x 6 robots x 8 steps
    model = model_of(cfg)
    pull = TeacherRegulariser(teacher, epochs=200, batch_size=32, learning_rate=1e-2)
    model.learn(192, callback=pull)
    assert pull.fits == 2  # after the first update and after the last
    assert distance(model) < 0.05 < distance(plain)
    late = TeacherRegulariser(teacher, epochs=1, batch_size=32, learning_rate=1e-3, after=96)
    model_of(cfg).learn(192, callback=late)
    assert late.fits == 1  # the first rollout starts at 0 < 96: its update is the critic's


def test_a_training_run_imitates_first_and_logs_it(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from training.sb3.trainer import train

    cfg = load_config(
        None,
        [
            *TINY_IMITATION,
            "pretrain.critic_timesteps=96",
            "total_timesteps=192",
            "checkpoint_every=0",
            "progress_bar=false",
        ],
    )
    model = train(cfg, tmp_path / "run")
    assert model.num_timesteps == 192
    events = list((tmp_path / "run" / "tb").rglob("events.*"))
    assert len(events) == 1
    acc = EventAccumulator(str(events[0]))
    acc.Reload()
    losses = acc.Scalars("pretrain/loss")
    assert [e.step for e in losses] == [0, 1, 2]
    assert all(np.isfinite(e.value) for e in losses)


def test_a_signal_during_imitation_marks_the_run_interrupted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json
    import os
    import signal

    import training.sb3.trainer as trainer
    from training.runs.signals import TrainingInterrupted

    def dagger_then_sigint(*args: object, **kwargs: object) -> list[dict[str, float]]:
        os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C during the first round
        return [{"round": 0.0, "samples": 1.0, "loss": 1.0, "dm_error": 1.0}]

    monkeypatch.setattr(trainer, "dagger", dagger_then_sigint)
    cfg = load_config(None, [*TINY_IMITATION, "total_timesteps=96", "progress_bar=false"])
    with pytest.raises(TrainingInterrupted, match="while imitating") as info:
        trainer.train(cfg, tmp_path / "run")
    assert info.value.exit_code == 130
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert (status["state"], status["signal"], status["checkpoint"]) == (
        "interrupted",
        "SIGINT",
        None,
    )
    assert status["sessions"][-1]["outcome"] == "interrupted"
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_the_teacher_is_the_rules_under_the_configured_reading(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from training.runs.config import ConfigError
    from training.sb3 import imitation

    with pytest.raises(ConfigError, match="did you mean 'gated'"):
        load_config(None, [*TINY_IMITATION, "pretrain.reading=gatd"])
    cfg = load_config(None, [*TINY_IMITATION, "pretrain.reading=gated", "pretrain.rounds=1"])
    readings: list[str] = []

    class Recording(LeeChongPolicy):
        def __init__(self, *args: object, reading: str = "default", **kw: object) -> None:
            readings.append(reading)
            super().__init__(*args, reading=reading, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(imitation, "LeeChongPolicy", Recording)
    dagger(model_of(cfg), cfg)
    assert readings == ["gated"]
