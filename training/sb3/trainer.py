"""PPO with parameter sharing on ``FlockingVecEnv``, trained in a run folder.

``train`` builds the model (or loads the checkpoint it resumes), then writes the run folder
(``training.runs.folder``), runs ``learn()`` and records how it ended in ``status.json``:
"finished" with ``model.zip``; "interrupted" by SIGINT/SIGTERM with a checkpoint where it
stopped (``TrainingInterrupted``); "failed" with the exception.

Same config and seed -> the same parameters (torch runs on the CPU with ``torch_threads``
threads, the env is seeded from ``seed``). A resumed run continues ``num_timesteps`` and the
TensorBoard curve, but is not bit-identical to an uninterrupted run (the worlds restart
from new episodes, seeded with ``seed + num_timesteps``).
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from baselines.lee_chong import LeeChongPolicy
from swarm_env.clitools import release
from training.runs.config import TrainConfig
from training.runs.folder import (
    EMBEDDED_KEY,
    MODEL_FILE,
    RunRecord,
    atomic_write,
    model_bytes,
    open_run_dir,
    train_again_command,
)
from training.runs.interrupts import failed, second_signal, stop_if_signalled
from training.runs.signals import ForcedStop, SignalStop, TrainingInterrupted
from training.sb3.callbacks import (
    CheckpointEvery,
    PaperMetricsCallback,
    ProgressBarCallback,
    RewardTermsCallback,
    StopOnSignal,
)
from training.sb3.checkpoints import init_weights, load_model
from training.sb3.exploration import install_shared_exploration
from training.sb3.features import NeighborAttentionExtractor
from training.sb3.imitation import FreezeActor, TeacherRegulariser, dagger, imitation_summary
from training.sb3.residual import ResidualActions, ResidualMlpPolicy
from training.sb3.vec_env import FlockingVecEnv

TB_NAME = "PPO"


def make_training_env(cfg: TrainConfig, seed: int) -> VecMonitor:
    """``FlockingVecEnv`` for ``cfg`` (world ``w`` seeded ``seed + w``) in SB3's ``VecMonitor``;
    with ``[residual] base = "rules"``, its actions are residuals on the rule controller's
    (``training.sb3.residual.ResidualActions``, inside the monitor)."""
    venv: VecEnv = FlockingVecEnv(
        n_worlds=cfg.n_worlds, seed=seed, torch_threads=cfg.torch_threads, **cfg.env
    )
    if cfg.residual.base:
        res = cfg.residual
        rules = LeeChongPolicy(params=cfg.params, reading=res.reading)
        venv = ResidualActions(venv, rules.act, res.scale)
    return VecMonitor(venv)


def policy_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of ``cfg``: the heads' sizes and, for ``policy = "attention"``,
    the features extractor (``training.sb3.features``) with the env's layout and sensing radius."""
    p = cfg.ppo
    kwargs: dict[str, Any] = {
        "net_arch": {"pi": list(p.net_arch), "vf": list(p.net_arch)},
        "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[p.activation_fn],
        "log_std_init": p.log_std_init,
    }
    if cfg.policy == "attention":
        params = cfg.params
        kwargs["features_extractor_class"] = NeighborAttentionExtractor
        kwargs["features_extractor_kwargs"] = {
            "n_neighbors": params.n_neighbors,
            "n_lidar_rays": params.n_lidar_rays,
            "scale": params.sensing_radius,
            "embed_dim": cfg.attention.embed_dim,
            "n_heads": cfg.attention.n_heads,
        }
    return kwargs


def make_model(cfg: TrainConfig, venv: VecMonitor) -> PPO:
    """A fresh PPO (CPU) with ``cfg.ppo`` and ``cfg.policy``; ``train`` gives it its logger."""
    p = cfg.ppo
    return PPO(
        # A residual run saves its policy as such: a bare PPO.load of it refuses to act alone.
        ResidualMlpPolicy if cfg.residual.base else "MlpPolicy",
        venv,
        learning_rate=p.learning_rate,
        n_steps=p.n_steps,
        batch_size=p.batch_size,
        n_epochs=p.n_epochs,
        gamma=p.gamma,
        gae_lambda=p.gae_lambda,
        clip_range=p.clip_range,
        ent_coef=p.ent_coef,
        vf_coef=p.vf_coef,
        max_grad_norm=p.max_grad_norm,
        target_kl=p.target_kl or None,
        policy_kwargs=policy_kwargs(cfg),
        seed=cfg.seed,
        device="cpu",
        verbose=cfg.verbose,
    )


def _callbacks(
    cfg: TrainConfig, record: RunRecord, stop: SignalStop
) -> tuple[list[BaseCallback], StopOnSignal, ProgressBarCallback | None]:
    stopper = StopOnSignal(stop)
    callbacks: list[BaseCallback] = [stopper, RewardTermsCallback(), PaperMetricsCallback()]
    pre = cfg.pretrain
    if pre.teacher and pre.critic_timesteps > 0:
        callbacks.append(FreezeActor(pre.critic_timesteps))
    if cfg.residual.base and cfg.residual.critic_timesteps > 0:
        callbacks.append(FreezeActor(cfg.residual.critic_timesteps))
    if pre.teacher and pre.bc_epochs > 0:
        callbacks.append(
            TeacherRegulariser(
                LeeChongPolicy(params=cfg.params, reading=pre.reading).act,
                epochs=pre.bc_epochs,
                batch_size=pre.batch_size,
                learning_rate=pre.bc_learning_rate,
                after=pre.critic_timesteps,
                seed=cfg.seed,
            )
        )
    if cfg.checkpoint_every > 0:
        callbacks.append(CheckpointEvery(record, max(1, cfg.checkpoint_every // cfg.num_envs)))
    bar = ProgressBarCallback() if cfg.progress_bar else None
    if bar is not None:
        callbacks.append(bar)
    return callbacks, stopper, bar


def _imitate(model: PPO, cfg: TrainConfig, record: RunRecord, stop: SignalStop) -> None:
    """DAgger from ``cfg.pretrain``'s teacher before PPO (``training.sb3.imitation``), logged to
    TensorBoard under ``pretrain/``. A signal during it ends the run with no checkpoint
    (a partly imitated actor is not a state to resume from): it raises
    ``TrainingInterrupted`` saying to start again."""

    def log(row: dict[str, float]) -> None:
        for key, value in row.items():
            model.logger.record(f"pretrain/{key}", value)
        model.logger.dump(step=int(row["round"]))

    rows = dagger(model, cfg, log=log, should_stop=lambda: stop.signum is not None)
    if stop.signum is not None:
        name = signal.Signals(stop.signum).name
        record.end_session("interrupted")
        record.write(state="interrupted", timesteps=0, signal=name)
        raise TrainingInterrupted(
            stop.signum,
            f"interrupted by {name} while imitating the teacher, before PPO; nothing to "
            f"resume: {train_again_command(record.run_dir)}",
        )
    print(imitation_summary(rows))


def _set_logger(model: PPO, cfg: TrainConfig, record: RunRecord) -> None:
    outputs = ["stdout", "tensorboard"] if cfg.verbose >= 1 else ["tensorboard"]
    # One curve per run folder, tb/PPO_1, also for a resumed run (SB3's own numbering would
    # give a branch PPO_0 and cannot tell a branch from a continuation).
    model.set_logger(configure(str(record.run_dir / "tb" / f"{TB_NAME}_1"), outputs))


def _learn(model: PPO, cfg: TrainConfig, record: RunRecord, stop: SignalStop) -> bool:
    """Run ``learn()`` to ``cfg.total_timesteps``; True if it finished, False if signalled."""
    callbacks, stopper, bar = _callbacks(cfg, record, stop)
    try:
        model.learn(
            total_timesteps=cfg.total_timesteps - model.num_timesteps,
            callback=CallbackList(callbacks),
            log_interval=cfg.log_interval,
            tb_log_name=TB_NAME,
            reset_num_timesteps=False,
        )
    finally:
        if bar is not None:
            bar.close()
    return not stopper.stopped


def train(
    cfg: TrainConfig,
    run_dir: Path,
    resume: Path | None = None,
    *,
    in_place: bool = False,
    replace: bool = False,
) -> PPO:
    """Train to ``cfg.total_timesteps`` (from ``resume``'s count if given) in ``run_dir``.

    The model is built (or the checkpoint loaded and checked) before anything is written.
    ``in_place`` continues the interrupted run of ``run_dir`` (``can_continue_in_place``);
    ``replace`` first removes a previous run's files from ``run_dir`` (``--overwrite``).
    ``model.zip`` is written only when training finished. On SIGINT or SIGTERM it saves a
    checkpoint, marks the run interrupted and raises ``TrainingInterrupted``.
    """
    try:
        return _train(cfg, run_dir, resume, in_place, replace)
    finally:
        # The run folder was claimed when it was chosen (training.runs.folder.choose_run_dir);
        # once its run has ended another process may take it (--overwrite, --resume).
        release(run_dir)


def _train(
    cfg: TrainConfig, run_dir: Path, resume: Path | None, in_place: bool, replace: bool
) -> PPO:
    torch.set_num_threads(cfg.torch_threads)
    with SignalStop(armed=False):
        venv = make_training_env(cfg, cfg.seed)
        try:
            model = make_model(cfg, venv) if resume is None else load_model(resume, cfg, venv)
            init = cfg.init_path
            if resume is None and init is not None:
                init_weights(model, init, venv)
            install_shared_exploration(model, cfg.params.n_robots, cfg.ppo.exploration_share)
            # Saved in every zip of the run (SB3 saves the model's attributes): a model file
            # on its own still says how it acts (training.evaluation.specs.read_run_config).
            setattr(model, EMBEDDED_KEY, cfg.to_dict())
        except BaseException:
            venv.close()
            raise
    with SignalStop(armed=True) as stop:
        try:
            _run(model, cfg, run_dir, stop, resume, in_place, replace)
        finally:
            stop.hold()
            venv.close()
    return model


def _run(
    model: PPO,
    cfg: TrainConfig,
    run_dir: Path,
    stop: SignalStop,
    resume: Path | None,
    in_place: bool,
    replace: bool,
) -> None:
    """``train``'s part once the model exists: the folder, ``learn()``, how it ended."""
    record: RunRecord | None = None
    try:
        open_run_dir(run_dir, cfg, replace, in_place)
        start = model.num_timesteps
        record = RunRecord.start(run_dir, cfg, start, resume, in_place)
        _set_logger(model, cfg, record)
        # A resumed run never imitates again, nor does one started from a model's weights.
        if resume is None and cfg.pretrain.teacher and not cfg.init_from:
            t0 = time.perf_counter()
            _imitate(model, cfg, record, stop)
            print(f"imitation took {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        finished = _learn(model, cfg, record, stop)
    except ForcedStop as e:
        raise second_signal(record, e.signum, model.num_timesteps, run_dir) from None
    except TrainingInterrupted:
        raise  # already recorded as interrupted (a signal during imitation)
    except Exception as e:
        failed(stop, record, model.num_timesteps, e)
        raise
    stop_if_signalled(
        stop, record, finished, model.num_timesteps, lambda: record.save_checkpoint(model)
    )
    atomic_write(run_dir / MODEL_FILE, model_bytes(model))
    record.end_session("finished")
    record.write(state="finished", timesteps=model.num_timesteps, model=MODEL_FILE)
    seconds = time.perf_counter() - t0
    done = model.num_timesteps - start
    print(
        f"trained {done} timesteps (now {model.num_timesteps}) in {seconds:.1f} s "
        f"({done / max(seconds, 1e-9):,.0f} timesteps/s); saved {run_dir / MODEL_FILE}"
    )
