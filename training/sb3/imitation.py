"""Imitation of the rule controller before PPO: DAgger, then a critic warm-up.

PPO from random weights finds a fast travelling blob, not the paper's lattice (docs/results.md):
the lattice is a narrow target that a random policy almost never visits. The rule controller
(``baselines.lee_chong.LeeChongPolicy``) acts from the same observation a learned policy
gets and has no state between steps, so any observation can be labelled with its action.
DAgger (Ross, Gordon & Bagnell, AISTATS 2011) uses that:

- round 0 rolls the teacher out in the training worlds and records (observation, teacher
  action) for every robot and step;
- round r >= 1 rolls out a mixture: each world follows the teacher with probability
  ``0.5**r`` and the student otherwise, and every visited observation is labelled with what
  the teacher would have done there, so the student learns to recover from its own errors;
- after each round the actor (features extractor, policy head, mean action) is fitted by
  least squares to all the data so far.

Then ``FreezeActor`` keeps the actor fixed for the first ``critic_timesteps`` of PPO, so
that the value function is fitted to the imitated policy before its advantages move the
actor; otherwise the first updates follow a random critic and undo the imitation.

PPO from the imitated weights still drifts away from the lattice (docs/results.md: the
per-robot critic explains about a tenth of the return's variance, so most of each update is
noise). ``TeacherRegulariser`` holds it near the teacher: after each PPO update it fits the
actor, by the same least squares, to the teacher's actions on the observations of the
rollout just used, for ``bc_epochs`` epochs. The labels are the teacher's on the states the
current policy visits, as in DAgger's later rounds. The fit pulls on every visited state
alike; PPO's updates push the actor away from the teacher only where the reward pays for
it, so the actor settles where the two balance. The teacher is the rule controller under the
reading ``[pretrain] reading``, as in DAgger.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy

from baselines.lee_chong import LeeChongPolicy
from swarm_env.metrics import distance_matrix_error
from training.runs.config import TrainConfig
from training.sb3.vec_env import FlockingVecEnv


def actor_parameters(policy: ActorCriticPolicy) -> list[torch.nn.Parameter]:
    """The parameters that shape the action: the (shared) features extractor, the policy
    MLP, the mean action head and the log standard deviation."""
    modules: list[torch.nn.Module] = [
        policy.features_extractor,
        policy.mlp_extractor.policy_net,
        policy.action_net,
    ]
    if not policy.share_features_extractor:
        modules[0] = policy.pi_features_extractor
    params = [p for m in modules for p in m.parameters()]
    return [*params, policy.log_std]


def mean_actions(policy: ActorCriticPolicy, obs: torch.Tensor) -> torch.Tensor:
    """The Gaussian policy's mean action (before SB3's clipping) for a batch of observations."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    assert isinstance(features, torch.Tensor)  # a tuple only for separate pi/vf extractors
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def fit_actor(
    policy: ActorCriticPolicy,
    obs: np.ndarray,
    targets: np.ndarray,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    rng: np.random.Generator,
) -> float:
    """Least-squares fit of the mean action to ``targets``; the last epoch's mean loss."""
    params = [p for p in actor_parameters(policy) if p is not policy.log_std]
    optimizer = torch.optim.Adam(params, lr=learning_rate)
    x = torch.as_tensor(obs)
    y = torch.as_tensor(targets)
    n = len(x)
    loss_sum = 0.0
    policy.set_training_mode(True)
    for _ in range(epochs):
        order = torch.as_tensor(rng.permutation(n))
        loss_sum = 0.0
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            loss = torch.nn.functional.mse_loss(mean_actions(policy, x[idx]), y[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            loss_sum += loss.item() * len(idx)
    policy.set_training_mode(False)
    return loss_sum / n


def _world_dm_error(venv: FlockingVecEnv) -> float:
    p = venv.params
    return float(
        np.nanmean(
            [distance_matrix_error(w.positions, p.sensing_radius, p.d_u) for w in venv.worlds]
        )
    )


def dagger(
    model: PPO,
    cfg: TrainConfig,
    *,
    log: Callable[[dict[str, float]], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> list[dict[str, float]]:
    """Fit ``model``'s actor to the teacher of ``cfg.pretrain`` by DAgger (module docstring).

    Runs in its own worlds (seeded ``cfg.seed + 1_000_000`` so they do not repeat PPO's),
    then sets the actor's log standard deviation to ``cfg.pretrain.log_std``. Returns one
    row per round: the mixture's teacher probability, the samples so far, the fit's loss and
    the Distance-Matrix error of the worlds at the round's end. ``log`` gets each row as it
    is made; ``should_stop`` is asked between rounds (True ends the imitation early).
    """
    pre = cfg.pretrain
    if pre.teacher != "rules":
        raise ValueError(f"pretrain.teacher must be 'rules' to imitate, got {pre.teacher!r}")
    venv = FlockingVecEnv(
        n_worlds=cfg.n_worlds, seed=cfg.seed + 1_000_000, torch_threads=None, **cfg.env
    )
    teacher = LeeChongPolicy(params=venv.params, reading=pre.reading)
    rng = np.random.default_rng(cfg.seed)
    policy = model.policy
    n = venv.n_robots
    obs_rounds: list[np.ndarray] = []
    act_rounds: list[np.ndarray] = []
    rows: list[dict[str, float]] = []
    try:
        obs = venv.reset()
        for r in range(pre.rounds):
            beta = 0.5**r
            teacher_worlds = np.repeat(rng.random(venv.n_worlds) < beta, n)
            round_obs = np.empty((pre.steps, venv.num_envs, venv.obs_dim), np.float32)
            round_act = np.empty((pre.steps, venv.num_envs, 2), np.float32)
            for t in range(pre.steps):
                expert = teacher.act(obs)
                round_obs[t], round_act[t] = obs, expert
                action = expert
                if not teacher_worlds.all():
                    with torch.no_grad():
                        student = mean_actions(policy, torch.as_tensor(obs)).numpy()
                    action = np.where(teacher_worlds[:, None], expert, np.clip(student, -1, 1))
                obs, _, _, _ = venv.step(action)
            obs_rounds.append(round_obs.reshape(-1, venv.obs_dim))
            act_rounds.append(round_act.reshape(-1, 2))
            loss = fit_actor(
                policy,
                np.concatenate(obs_rounds),
                np.concatenate(act_rounds),
                epochs=pre.epochs,
                batch_size=pre.batch_size,
                learning_rate=pre.learning_rate,
                rng=rng,
            )
            row = {
                "round": float(r),
                "teacher_probability": beta,
                "samples": float(sum(len(o) for o in obs_rounds)),
                "loss": loss,
                "dm_error": _world_dm_error(venv),
            }
            rows.append(row)
            if log is not None:
                log(row)
            if should_stop():
                break
    finally:
        venv.close()
    with torch.no_grad():
        policy.log_std.fill_(pre.log_std)
    return rows


class FreezeActor(BaseCallback):
    """Keeps the actor's parameters out of PPO's updates until ``num_timesteps >= until``.

    Based on the model's timestep count, so a run resumed past ``until`` trains all
    parameters at once, and one resumed before it freezes the actor for the rest.
    """

    def __init__(self, until: int) -> None:
        super().__init__()
        self.until = until
        self.frozen = False

    def _set(self, frozen: bool) -> None:
        policy = self.model.policy
        assert isinstance(policy, ActorCriticPolicy)
        for p in actor_parameters(policy):
            p.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set(self.model.num_timesteps < self.until)

    def _on_rollout_start(self) -> None:
        if self.frozen and self.model.num_timesteps >= self.until:
            self._set(False)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.frozen:
            self._set(False)


class TeacherRegulariser(BaseCallback):
    """After each PPO update, ``epochs`` of least-squares fit of the actor to the teacher's
    actions on the observations of the rollout that update used (module docstring).

    The rollout's observations are taken at its end (SB3 replaces the buffer's arrays, not
    their contents, when the next rollout starts, so no copy is needed) and fitted at the
    start of the next rollout, after ``train()``. A rollout that starts before ``after``
    timesteps is left out: its update is the critic's alone (``FreezeActor`` with the same
    bound frees the actor at the first rollout start at or past it). The last epoch's loss
    is logged as ``pretrain/regulariser_loss``. With ``policy = "attention"`` the features
    extractor is shared by the actor and the critic, so the fit moves the critic's inputs
    too. Each fit starts a fresh Adam (``fit_actor``), as each DAgger round does.
    """

    def __init__(
        self,
        teacher: Callable[[np.ndarray], np.ndarray],
        *,
        epochs: int,
        batch_size: int,
        learning_rate: float,
        after: int = 0,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.teacher = teacher
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.after = after
        self.rng = np.random.default_rng(seed)
        self.pending: np.ndarray | None = None
        self.active = False
        self.fits = 0

    def _on_rollout_end(self) -> None:
        if self.active:
            assert isinstance(self.model, PPO)
            buffer = self.model.rollout_buffer
            self.pending = buffer.observations.reshape(-1, buffer.observations.shape[-1])

    def _fit(self) -> None:
        if self.pending is None:
            return
        obs, self.pending = self.pending, None
        # The buffer must have been given new arrays since (SB3's reset does so): fitting
        # the current rollout's arrays would fit states PPO has not trained on yet.
        assert isinstance(self.model, PPO)
        assert obs.base is not self.model.rollout_buffer.observations
        policy = self.model.policy
        assert isinstance(policy, ActorCriticPolicy)
        loss = fit_actor(
            policy,
            obs,
            self.teacher(obs).astype(np.float32),
            epochs=self.epochs,
            batch_size=self.batch_size,
            learning_rate=self.learning_rate,
            rng=self.rng,
        )
        self.fits += 1
        self.logger.record("pretrain/regulariser_loss", loss)

    def _on_rollout_start(self) -> None:
        self._fit()
        self.active = self.model.num_timesteps >= self.after

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._fit()  # after the last update


def imitation_summary(rows: list[dict[str, Any]]) -> str:
    """One line of the last DAgger round, for the console."""
    last = rows[-1]
    return (
        f"imitated the rules: {len(rows)} DAgger rounds, {int(last['samples']):,} samples, "
        f"loss {last['loss']:.4f}, Distance-Matrix error {last['dm_error']:.3f}"
    )
