"""PPO with parameter sharing on ``FlockingVecEnv``: ``swarm-env train ...`` runs ``main``.

One run directory holds everything about a run::

    <output_dir>/<run_name>/
        config.toml                  the exact config (reload it with --config)
        model.zip                    the final model (SB3 PPO.load)
        checkpoints/model_<T>_steps.zip   every checkpoint_every timesteps
        tb/PPO_1/                    TensorBoard: SB3's losses, rollout/ep_rew_mean, and
                                     reward_terms/<term> (each term's mean per robot-step)

Examples::

    swarm-env train --config configs/fig7_small.toml
    swarm-env train --scenario corridor --n-robots 10 --total-timesteps 200000 --seed 1
    swarm-env train --config configs/fig7_small.toml --set ppo.learning_rate=1e-4
    swarm-env train --resume runs/fig7_n20_s0/checkpoints/model_200000_steps.zip

Same config and seed -> the same parameters (torch runs on the CPU with ``torch_threads``
threads, the env is seeded from ``seed``). A resumed run continues ``num_timesteps`` and the
TensorBoard curve, but is not bit-identical to an uninterrupted run (the worlds restart
from new episodes, seeded with ``seed + num_timesteps``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecMonitor

from swarm_env.rewards import TERMS
from training.config import ConfigError, TrainConfig, load_config, read_toml
from training.vec_env import FlockingVecEnv

# Keys a resumed run may change; any other change would make it a different experiment.
RESUMABLE_CHANGES = (
    "total_timesteps",
    "checkpoint_every",
    "torch_threads",
    "progress_bar",
    "log_interval",
    "verbose",
)
TB_NAME = "PPO"


class RewardTermsCallback(BaseCallback):
    """Logs each reward term's mean per robot-step over a rollout as ``reward_terms/<name>``.

    Reads the batch arrays ``FlockingVecEnv`` puts in ``infos[0]["reward_terms"]``: a few
    means per step, no per-robot work.
    """

    def __init__(self) -> None:
        super().__init__()
        self._sums = np.zeros(len(TERMS))
        self._count = 0

    def _on_rollout_start(self) -> None:
        self._sums[:] = 0.0
        self._count = 0

    def _on_step(self) -> bool:
        terms = self.locals["infos"][0].get("reward_terms")
        if terms:
            self._sums += [float(terms[name].mean()) for name in TERMS]
            self._count += 1
        return True

    def _on_rollout_end(self) -> None:
        if self._count == 0:
            return
        means = self._sums / self._count
        for name, value in zip(TERMS, means, strict=True):
            self.logger.record(f"reward_terms/{name}", float(value))
        self.logger.record("reward_terms/total", float(means.sum()))


class ProgressBarCallback(BaseCallback):
    """A tqdm bar over timesteps, with the mean episode return of recent episodes.

    SB3's own ``progress_bar=True`` needs ``rich`` as well as tqdm; this needs tqdm only
    (a dependency of swarm_env).
    """

    def __init__(self) -> None:
        super().__init__()
        self.pbar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        # PPO collects whole rollouts, so it stops at the first multiple of the rollout
        # size past the request: make that the bar's end.
        start = self.model.num_timesteps
        rollout = getattr(self.model, "n_steps", 1) * self.training_env.num_envs
        total = start + -(-(int(self.locals["total_timesteps"]) - start) // rollout) * rollout
        self.pbar = tqdm(
            total=total,
            initial=self.model.num_timesteps,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
        )

    def _on_step(self) -> bool:
        self.pbar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.ep_info_buffer
        if buf:
            self.pbar.set_postfix(ep_rew_mean=f"{np.mean([e['r'] for e in buf]):.1f}")

    def _on_training_end(self) -> None:
        self.pbar.close()


def make_training_env(cfg: TrainConfig, seed: int) -> VecMonitor:
    """``FlockingVecEnv`` for ``cfg`` (world ``w`` seeded ``seed + w``) in SB3's ``VecMonitor``."""
    return VecMonitor(FlockingVecEnv(n_worlds=cfg.n_worlds, seed=seed, **cfg.env))


def make_model(cfg: TrainConfig, venv: VecMonitor, run_dir: Path) -> PPO:
    """A fresh PPO (MlpPolicy, CPU) with ``cfg.ppo``, logging to ``run_dir/tb``."""
    p = cfg.ppo
    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[p.activation_fn]
    return PPO(
        "MlpPolicy",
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
        policy_kwargs={
            "net_arch": {"pi": list(p.net_arch), "vf": list(p.net_arch)},
            "activation_fn": activation,
            "log_std_init": p.log_std_init,
        },
        tensorboard_log=str(run_dir / "tb"),
        seed=cfg.seed,
        device="cpu",
        verbose=cfg.verbose,
    )


def new_run_dir(cfg: TrainConfig) -> Path:
    """``output_dir/run_name``, or with ``_2``, ``_3``... if that exists and is not empty."""
    base = Path(cfg.output_dir) / (cfg.run_name or cfg.default_run_name)
    path, k = base, 1
    while path.exists() and any(path.iterdir()):
        k += 1
        path = base.with_name(f"{base.name}_{k}")
    path.mkdir(parents=True, exist_ok=True)
    return path


def run_dir_of(checkpoint: Path) -> Path:
    """The run directory of a checkpoint (``run/checkpoints/x.zip``) or a model (``run/x.zip``)."""
    parent = checkpoint.resolve().parent
    return parent.parent if parent.name == "checkpoints" else parent


def train(cfg: TrainConfig, run_dir: Path, resume: Path | None = None) -> PPO:
    """Train to ``cfg.total_timesteps`` (from ``resume``'s count if given); save to ``run_dir``.

    Writes ``config.toml`` first, so a crashed run still says what it was; on Ctrl-C saves
    the model so far to ``model.zip`` and re-raises.
    """
    torch.set_num_threads(cfg.torch_threads)
    cfg.save(run_dir / "config.toml")
    venv = make_training_env(cfg, cfg.seed)
    if resume is None:
        model = make_model(cfg, venv, run_dir)
    else:
        model = PPO.load(resume, env=venv, device="cpu", tensorboard_log=str(run_dir / "tb"))
        model.verbose = cfg.verbose
        # New episodes, but reproducible from the checkpoint.
        model.set_random_seed(cfg.seed + model.num_timesteps)
    start_timesteps = model.num_timesteps
    remaining = cfg.total_timesteps - start_timesteps
    callbacks: list[BaseCallback] = [RewardTermsCallback()]
    if cfg.checkpoint_every > 0:
        callbacks.append(
            CheckpointCallback(
                save_freq=max(1, cfg.checkpoint_every // cfg.num_envs),
                save_path=str(run_dir / "checkpoints"),
                name_prefix="model",
            )
        )
    if cfg.progress_bar:
        callbacks.append(ProgressBarCallback())
    t0 = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=CallbackList(callbacks),
                log_interval=cfg.log_interval,
                tb_log_name=TB_NAME,
                reset_num_timesteps=resume is None,
            )
    except KeyboardInterrupt:
        model.save(run_dir / "model.zip")
        print(f"interrupted at {model.num_timesteps} timesteps; saved {run_dir / 'model.zip'}")
        raise
    finally:
        venv.close()
    model.save(run_dir / "model.zip")
    seconds = time.perf_counter() - t0
    done = model.num_timesteps - start_timesteps
    print(
        f"trained {done} timesteps (now {model.num_timesteps}) in {seconds:.1f} s "
        f"({done / max(seconds, 1e-9):,.0f} timesteps/s); saved {run_dir / 'model.zip'}"
    )
    return model


def build_parser() -> argparse.ArgumentParser:
    """The ``swarm-env train`` flags (each named flag is a shortcut for one ``--set``)."""
    p = argparse.ArgumentParser(
        prog="swarm-env train",
        description="Train a shared PPO policy for every robot (SB3, CPU) on FlockingVecEnv.",
        epilog="Precedence: defaults < --config file < --set and the named flags.",
    )
    p.add_argument("--config", type=Path, help="a TOML config (see configs/*.toml)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, dotted: ppo.learning_rate=1e-4, env.reward_weights.safety=2",
    )
    p.add_argument("--resume", type=Path, metavar="CHECKPOINT.zip", help="continue a run")
    p.add_argument("--seed", type=int)
    p.add_argument("--total-timesteps", type=int)
    p.add_argument("--n-worlds", type=int)
    p.add_argument("--scenario", help="open, fig7, fig9 or corridor")
    p.add_argument("--n-robots", type=int)
    p.add_argument("--max-cycles", type=int)
    p.add_argument("--checkpoint-every", type=int, help="timesteps; 0 = no checkpoints")
    p.add_argument("--output-dir")
    p.add_argument("--run-name")
    p.add_argument("--torch-threads", type=int)
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int)
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    return p


FLAG_KEYS = {
    "seed": "seed",
    "total_timesteps": "total_timesteps",
    "n_worlds": "n_worlds",
    "scenario": "env.scenario",
    "n_robots": "env.n_robots",
    "max_cycles": "env.max_cycles",
    "checkpoint_every": "checkpoint_every",
    "output_dir": "output_dir",
    "run_name": "run_name",
    "torch_threads": "torch_threads",
    "verbose": "verbose",
}


def flag_values(args: argparse.Namespace) -> dict[str, Any]:
    """The named flags that were given, as dotted config keys (applied after ``--set``)."""
    out = {key: getattr(args, attr) for attr, key in FLAG_KEYS.items()}
    out = {k: v for k, v in out.items() if v is not None}
    if args.no_progress_bar:
        out["progress_bar"] = False
    return out


def resolve(args: argparse.Namespace) -> tuple[TrainConfig, Path | None]:
    """The config to run and, when resuming, the run directory to continue."""
    overrides, values = args.overrides, flag_values(args)
    if args.resume is None:
        return load_config(args.config, overrides, values), None
    if args.config is not None:
        raise ConfigError("--resume takes the config from the run directory; drop --config")
    if not args.resume.is_file():
        raise ConfigError(f"--resume: no such checkpoint {args.resume}")
    run_dir = run_dir_of(args.resume)
    saved_path = run_dir / "config.toml"
    saved = TrainConfig.from_dict(read_toml(saved_path), source=str(saved_path))
    cfg = load_config(saved_path, overrides, values)
    changed = [
        f.name
        for f in dataclasses.fields(TrainConfig)
        if getattr(cfg, f.name) != getattr(saved, f.name) and f.name not in RESUMABLE_CHANGES
    ]
    if changed:
        raise ConfigError(
            f"--resume cannot change {changed} (only {list(RESUMABLE_CHANGES)}); "
            "start a new run instead"
        )
    return cfg, run_dir


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), train, return an exit code (2: bad config)."""
    args = build_parser().parse_args(argv)
    try:
        cfg, run_dir = resolve(args)
    except ConfigError as e:
        print(f"swarm-env train: error: {e}", file=sys.stderr)
        return 2
    if args.print_config:
        print(cfg.to_toml(), end="")
        return 0
    if run_dir is None:
        run_dir = new_run_dir(cfg)
    print(f"run directory: {run_dir}")
    train(cfg, run_dir, resume=args.resume)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
