"""PPO with parameter sharing on ``FlockingVecEnv``: ``swarm-env train ...`` runs ``main``.

One run folder holds everything about a run::

    <output_dir>/<run_name>/
        config.toml                       the exact config (reload it with --config)
        status.json                       state ("running", "interrupted", "finished",
                                          "failed"), timesteps, latest checkpoint, origin
        model.zip                         the final model (SB3 PPO.load); only once finished
        checkpoints/model_<T>_steps.zip   every checkpoint_every timesteps, and where a
                                          signal stopped the run
        tb/PPO_1/                         TensorBoard: SB3's losses, rollout/ep_rew_mean, and
                                          reward_terms/<term> (each term's mean per robot-step)

Examples::

    swarm-env train --config configs/fig7_short.toml
    swarm-env train --scenario corridor --n-robots 10 --total-timesteps 200000 --seed 1
    swarm-env train --config configs/fig7_short.toml --set ppo.learning_rate=1e-4
    swarm-env train --resume runs/fig7_n20_s0/checkpoints/model_200000_steps.zip

The rules (docs/training.md has them in full):

- **Output folder.** ``output_dir/run_name`` if it is absent or empty, else the next free
  ``_2``, ``_3``... (``swarm_env.clitools.output_dir``, the rule of every command);
  ``--overwrite`` replaces the previous run's files in it instead.
- **Signals.** SIGINT (Ctrl-C) or SIGTERM stops at the next env step, saves a checkpoint,
  marks the run "interrupted" in ``status.json``, prints one line with the command that
  resumes it, and exits 130 (SIGTERM: 143). A second signal stops at once without saving.
- **Resume.** ``--resume`` of the checkpoint an interrupted run stopped at continues that
  run in its folder (same TensorBoard curve). Any other checkpoint (an older one, one of a
  finished or crashed run) starts a new branch in a new folder, ``<run>_from<T>``: a
  resume never replaces a newer result.
- **Bad input** (config, folders, checkpoint) is one line and exit status 2, found before
  any folder is made.

Same config and seed -> the same parameters (torch runs on the CPU with ``torch_threads``
threads, the env is seeded from ``seed``). A resumed run continues ``num_timesteps`` and the
TensorBoard curve, but is not bit-identical to an uninterrupted run (the worlds restart
from new episodes, seeded with ``seed + num_timesteps``).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import os
import shlex
import shutil
import signal
import sys
import threading
import time
import zipfile
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecMonitor

from swarm_env.clitools import (
    CommandError,
    Parser,
    check_writable,
    nonnegative_int,
    output_dir,
    positive_int,
)
from swarm_env.rewards import TERMS
from training.config import ConfigError, TrainConfig, load_config, read_toml
from training.vec_env import FlockingVecEnv

# Keys a resumed run may change; any other change would make it a different experiment.
# output_dir and run_name only say where the new branch goes.
RESUMABLE_CHANGES = (
    "total_timesteps",
    "checkpoint_every",
    "torch_threads",
    "progress_bar",
    "log_interval",
    "verbose",
    "output_dir",
    "run_name",
)
TB_NAME = "PPO"
STATUS_FILE = "status.json"
CONFIG_FILE = "config.toml"
MODEL_FILE = "model.zip"
# What a previous run leaves in its folder: --overwrite removes these and nothing else.
RUN_FILES = (CONFIG_FILE, STATUS_FILE, MODEL_FILE, "checkpoints", "tb")
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


# ---- signals -------------------------------------------------------------------------------
class TrainingInterrupted(Exception):
    """Training stopped by a signal; ``str(e)`` is the one line to print.

    ``exit_code`` is ``128 + signum``, the shell's convention (130 for SIGINT, 143 for
    SIGTERM); ``checkpoint`` is the file that resumes the run, or None.
    """

    def __init__(self, signum: int, message: str, checkpoint: Path | None = None) -> None:
        super().__init__(message)
        self.signum = signum
        self.exit_code = 128 + signum
        self.checkpoint = checkpoint


class _ForcedStop(Exception):
    """A second signal: stop at once, wherever training is."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class SignalStop:
    """Catches SIGINT and SIGTERM while active (a context manager; main thread only; a
    signal the process was started ignoring stays ignored).

    Armed (training is running): the first signal is recorded, and ``StopOnSignal`` ends
    ``learn()`` at the next env step, so the checkpoint holds a consistent model; a second
    one raises ``_ForcedStop`` at once, for a user who will not wait for a gradient phase;
    any later one is ignored so the clean-up is not cut short. Not armed (set-up, nothing
    written yet): a signal raises ``TrainingInterrupted`` at once.
    """

    def __init__(self, armed: bool) -> None:
        self.armed = armed
        self.signum: int | None = None
        self._forced = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> SignalStop:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                # An ignored signal stays ignored (a background job of a script ignores
                # SIGINT so that Ctrl-C in the terminal does not reach it).
                if signal.getsignal(s) is not signal.SIG_IGN:
                    self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._previous.items():
            # None: a handler not set from Python; the default is the closest we can restore.
            signal.signal(s, signal.SIG_DFL if handler is None else handler)

    def hold(self) -> None:
        """Ignore further signals from now on (the run is being saved)."""
        self._forced = True

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if not self.armed:
            raise TrainingInterrupted(
                signum, f"interrupted by {name} before training started; nothing was written"
            )
        if self.signum is None:
            self.signum = signum
        elif not self._forced:
            self._forced = True
            raise _ForcedStop(signum)


# ---- the run folder's record ---------------------------------------------------------------
def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader (or a kill) sees the old file or the new.

    A checkpoint or status cut short by a signal or a crash would look valid by its name.
    """
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _model_bytes(model: BaseAlgorithm) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """The run folder's ``status.json``, or None if it has none (or not a readable one)."""
    try:
        data = json.loads((run_dir / STATUS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


class RunRecord:
    """A run folder's ``status.json`` and the checkpoints it names, kept up to date.

    Every write is atomic. ``status`` holds ``state``, ``timesteps`` (trained so far),
    ``total_timesteps``, ``checkpoint`` and ``checkpoint_timesteps`` (the latest checkpoint,
    relative to the run folder), ``model`` (``model.zip`` once finished), ``resumed_from``
    (the checkpoint a branch started from), ``signal`` and ``resume_command`` (when
    interrupted), ``error`` (when failed), ``sessions`` (one entry per process that trained
    the run: its start and end timesteps and how it ended), ``pid`` and ``updated``.
    """

    def __init__(self, run_dir: Path, status: dict[str, Any]) -> None:
        self.run_dir = run_dir
        self.status = status

    @classmethod
    def start(
        cls, run_dir: Path, cfg: TrainConfig, timesteps: int, resume: Path | None, in_place: bool
    ) -> RunRecord:
        """The record of a run starting now; an in-place resume extends the old record."""
        old = read_status(run_dir) if in_place else None
        status = old or {
            "state": "running",
            "timesteps": timesteps,
            "total_timesteps": cfg.total_timesteps,
            "checkpoint": None,
            "checkpoint_timesteps": None,
            "model": None,
            "resumed_from": str(resume.resolve()) if resume is not None else None,
            "signal": None,
            "resume_command": None,
            "error": None,
            "pid": None,
            "updated": None,
            "sessions": [],
        }
        status.update(
            state="running",
            total_timesteps=cfg.total_timesteps,
            signal=None,
            resume_command=None,
            error=None,
            pid=os.getpid(),
        )
        session: dict[str, Any] = {"started": _now(), "start_timesteps": timesteps}
        if in_place and resume is not None:
            session["resumed_from"] = os.path.relpath(resume.resolve(), run_dir.resolve())
        status["sessions"].append(session)
        record = cls(run_dir, status)
        record.write()
        return record

    def write(self, **fields: Any) -> None:
        """Update ``fields`` and rewrite ``status.json``."""
        self.status.update(fields, updated=_now())
        self.status["sessions"][-1]["end_timesteps"] = self.status["timesteps"]
        text = json.dumps(self.status, indent=2) + "\n"
        _atomic_write(self.run_dir / STATUS_FILE, text.encode("utf-8"))

    def end_session(self, outcome: str) -> None:
        """Close this process's entry in ``sessions``: "finished", "interrupted", "failed"."""
        self.status["sessions"][-1].update(outcome=outcome, ended=_now())

    def save_checkpoint(self, model: BaseAlgorithm) -> Path:
        """``checkpoints/model_<T>_steps.zip`` (SB3's ``CheckpointCallback`` names)."""
        folder = self.run_dir / "checkpoints"
        folder.mkdir(exist_ok=True)
        path = folder / f"model_{model.num_timesteps}_steps.zip"
        _atomic_write(path, _model_bytes(model))
        self.write(
            timesteps=model.num_timesteps,
            checkpoint=str(path.relative_to(self.run_dir)),
            checkpoint_timesteps=model.num_timesteps,
        )
        return path

    @property
    def checkpoint(self) -> Path | None:
        name = self.status.get("checkpoint")
        return self.run_dir / name if name else None


def can_continue_in_place(run_dir: Path, checkpoint: Path) -> bool:
    """True if ``checkpoint`` is where ``run_dir``'s interrupted run stopped.

    Only then does continuing in the run folder replace nothing: no later checkpoint, model
    or TensorBoard point exists. A finished run, a crashed one ("running" with no process)
    and any older checkpoint are resumed as a new branch instead.
    """
    status = read_status(run_dir)
    if status is None or status.get("state") != "interrupted" or not status.get("checkpoint"):
        return False
    named = (run_dir / str(status["checkpoint"])).resolve()
    return named == checkpoint.resolve() and status.get("checkpoint_timesteps") == status.get(
        "timesteps"
    )


# ---- callbacks ---------------------------------------------------------------------------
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
        self.close()

    def close(self) -> None:
        if self.pbar is not None:
            self.pbar.close()
            self.pbar = None


class CheckpointEvery(BaseCallback):
    """A checkpoint every ``every`` env steps, written atomically and named in the status."""

    def __init__(self, record: RunRecord, every: int) -> None:
        super().__init__()
        self.record = record
        self.every = every

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.record.save_checkpoint(self.model)
        return True


class StopOnSignal(BaseCallback):
    """Ends ``learn()`` at the first env step after ``stop`` caught a signal."""

    def __init__(self, stop: SignalStop) -> None:
        super().__init__()
        self.stop = stop
        self.stopped = False

    def _on_step(self) -> bool:
        self.stopped = self.stop.signum is not None
        return not self.stopped


# ---- model ---------------------------------------------------------------------------------
def make_training_env(cfg: TrainConfig, seed: int) -> VecMonitor:
    """``FlockingVecEnv`` for ``cfg`` (world ``w`` seeded ``seed + w``) in SB3's ``VecMonitor``."""
    return VecMonitor(FlockingVecEnv(n_worlds=cfg.n_worlds, seed=seed, **cfg.env))


def make_model(cfg: TrainConfig, venv: VecMonitor) -> PPO:
    """A fresh PPO (MlpPolicy, CPU) with ``cfg.ppo``; ``train`` gives it its logger."""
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
        seed=cfg.seed,
        device="cpu",
        verbose=cfg.verbose,
    )


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The SB3 data of a PPO checkpoint (spaces, ``num_timesteps``...), without building it.

    Raises ``CommandError`` naming the file if it is missing, not a zip (a truncated zip is
    not one either), a zip that is not an SB3 model, or a model of another algorithm.
    """
    what = f"--resume {path}"
    if not path.is_file():
        raise CommandError(f"{what}: no such checkpoint" + (" (a folder)" if path.is_dir() else ""))
    if not zipfile.is_zipfile(path):
        raise CommandError(f"{what}: not a zip file (truncated or not an SB3 checkpoint)")
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
        if bad is not None:
            raise CommandError(f"{what}: a corrupt zip file ({bad!r} fails its CRC check)")
        data, params, _ = load_from_zip_file(path, device="cpu")
    except CommandError:
        raise
    except Exception as e:  # torch, zipfile and json errors alike mean: not a usable model
        raise CommandError(f"{what}: cannot read it as an SB3 model ({_first_line(e)})") from None
    needed = ("policy_class", "observation_space", "action_space", "num_timesteps")
    if data is None or not params or any(k not in data for k in needed):
        raise CommandError(
            f"{what}: a zip file, but not an SB3 model (no model data in it; truncated?)"
        )
    policy = data["policy_class"]
    if not (isinstance(policy, type) and issubclass(policy, ActorCriticPolicy)):
        raise CommandError(f"{what}: not a PPO model (its policy is {policy!r})")
    return data


def _describe(space: Any) -> str:
    shape = getattr(space, "shape", None)
    return f"{type(space).__name__} of shape {shape}" if shape is not None else repr(space)


def load_model(path: Path, cfg: TrainConfig, venv: VecMonitor) -> PPO:
    """The PPO of checkpoint ``path`` on ``venv``; ``CommandError`` if it does not fit it."""
    data = read_checkpoint(path)
    for key in ("observation_space", "action_space"):
        theirs, ours = data[key], getattr(venv, key)
        if theirs != ours:
            a, b = _describe(theirs), _describe(ours)
            what = f"{a} vs {b}" if a != b else f"both {a}, other bounds"
            raise CommandError(
                f"--resume {path}: its {key.replace('_', ' ')} differs from the run's env "
                f"({what}); is it a checkpoint of another run?"
            )
    try:
        model = PPO.load(path, env=venv, device="cpu")
    except Exception as e:  # anything SB3 cannot rebuild is an unusable checkpoint
        raise CommandError(f"--resume {path}: cannot load it ({_first_line(e)})") from None
    model.verbose = cfg.verbose
    # New episodes, but reproducible from the checkpoint.
    model.set_random_seed(cfg.seed + model.num_timesteps)
    return model


# ---- training ------------------------------------------------------------------------------
def _open_run_dir(run_dir: Path, cfg: TrainConfig, replace: bool, in_place: bool) -> None:
    """Create the run folder (or clear a previous run's files, for --overwrite); config."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if replace and not in_place:
        for name in RUN_FILES:
            old = run_dir / name
            if old.is_dir():
                shutil.rmtree(old)
            elif old.exists():
                old.unlink()
    _atomic_write(run_dir / CONFIG_FILE, cfg.to_toml().encode("utf-8"))


def _callbacks(
    cfg: TrainConfig, record: RunRecord, stop: SignalStop
) -> tuple[list[BaseCallback], StopOnSignal, ProgressBarCallback | None]:
    stopper = StopOnSignal(stop)
    callbacks: list[BaseCallback] = [stopper, RewardTermsCallback()]
    if cfg.checkpoint_every > 0:
        callbacks.append(CheckpointEvery(record, max(1, cfg.checkpoint_every // cfg.num_envs)))
    bar = ProgressBarCallback() if cfg.progress_bar else None
    if bar is not None:
        callbacks.append(bar)
    return callbacks, stopper, bar


def _resume_command(checkpoint: Path) -> str:
    return f"swarm-env train --resume {shlex.quote(str(checkpoint))}"


def _interrupted(record: RunRecord, model: PPO, signum: int) -> TrainingInterrupted:
    """Save a checkpoint where the run stopped, mark it interrupted; the exception to raise."""
    name = signal.Signals(signum).name
    path = record.save_checkpoint(model)
    command = _resume_command(path)
    record.end_session("interrupted")
    record.write(state="interrupted", signal=name, resume_command=command)
    return TrainingInterrupted(
        signum,
        f"interrupted by {name} at {model.num_timesteps} timesteps; checkpoint {path}; "
        f"resume with: {command}",
        path,
    )


def _forced(record: RunRecord, model: PPO, signum: int) -> TrainingInterrupted:
    """A second signal: no save; point at the latest checkpoint, which resumes as a branch."""
    name = signal.Signals(signum).name
    ckpt = record.checkpoint
    record.end_session("interrupted")
    if ckpt is None:
        record.write(state="interrupted", signal=name, timesteps=model.num_timesteps)
        return TrainingInterrupted(
            signum,
            f"stopped at once by a second {name} at {model.num_timesteps} timesteps, before "
            f"any checkpoint; start again with: swarm-env train --config "
            f"{shlex.quote(str(record.run_dir / CONFIG_FILE))}",
        )
    command = _resume_command(ckpt)
    record.write(
        state="interrupted", signal=name, timesteps=model.num_timesteps, resume_command=command
    )
    return TrainingInterrupted(
        signum,
        f"stopped at once by a second {name} at {model.num_timesteps} timesteps, without "
        f"saving; latest checkpoint {ckpt} ({record.status['checkpoint_timesteps']} "
        f"timesteps); resume with: {command}",
        ckpt,
    )


def _learn(model: PPO, cfg: TrainConfig, record: RunRecord, stop: SignalStop) -> bool:
    """Run ``learn()`` to ``cfg.total_timesteps``; True if it finished, False if signalled."""
    callbacks, stopper, bar = _callbacks(cfg, record, stop)
    outputs = ["stdout", "tensorboard"] if cfg.verbose >= 1 else ["tensorboard"]
    # One curve per run folder, tb/PPO_1, also for a resumed run (SB3's own numbering would
    # give a branch PPO_0 and cannot tell a branch from a continuation).
    model.set_logger(configure(str(record.run_dir / "tb" / f"{TB_NAME}_1"), outputs))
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
    torch.set_num_threads(cfg.torch_threads)
    with SignalStop(armed=False):
        venv = make_training_env(cfg, cfg.seed)
        try:
            model = make_model(cfg, venv) if resume is None else load_model(resume, cfg, venv)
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
        _open_run_dir(run_dir, cfg, replace, in_place)
        start = model.num_timesteps
        record = RunRecord.start(run_dir, cfg, start, resume, in_place)
        t0 = time.perf_counter()
        finished = _learn(model, cfg, record, stop)
    except _ForcedStop as e:
        if record is None:
            name = signal.Signals(e.signum).name
            raise TrainingInterrupted(
                e.signum, f"interrupted by {name} while making {run_dir}; nothing trained"
            ) from None
        raise _forced(record, model, e.signum) from None
    except Exception as e:
        stop.hold()
        if record is not None:
            record.end_session("failed")
            record.write(state="failed", timesteps=model.num_timesteps, error=_first_line(e))
        raise
    stop.hold()
    if not finished:
        assert stop.signum is not None
        raise _interrupted(record, model, stop.signum)
    _atomic_write(run_dir / MODEL_FILE, _model_bytes(model))
    record.end_session("finished")
    record.write(state="finished", timesteps=model.num_timesteps, model=MODEL_FILE)
    seconds = time.perf_counter() - t0
    done = model.num_timesteps - start
    print(
        f"trained {done} timesteps (now {model.num_timesteps}) in {seconds:.1f} s "
        f"({done / max(seconds, 1e-9):,.0f} timesteps/s); saved {run_dir / MODEL_FILE}"
    )


# ---- the command ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``swarm-env train`` flags (each named flag is a shortcut for one ``--set``)."""
    p = Parser(
        prog="swarm-env train",
        description="Train a shared PPO policy for every robot (SB3, CPU) on FlockingVecEnv.",
        epilog=(
            "Precedence: defaults < --config file < --set and the named flags. Exit status: "
            "0 finished; 2 bad input (nothing written); 130 / 143 stopped by SIGINT / SIGTERM "
            "(a checkpoint saved, the run marked interrupted in status.json)."
        ),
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
    p.add_argument(
        "--resume",
        type=Path,
        metavar="CHECKPOINT.zip",
        help="continue from a checkpoint: in place if its run was interrupted there, else as "
        "a new run <run>_from<T> beside it",
    )
    p.add_argument("--seed", type=nonnegative_int)
    p.add_argument("--total-timesteps", type=positive_int)
    p.add_argument("--n-worlds", type=positive_int)
    p.add_argument("--scenario", help="open, fig7, fig9 or corridor")
    p.add_argument("--n-robots", type=positive_int)
    p.add_argument("--max-cycles", type=positive_int)
    p.add_argument("--checkpoint-every", type=nonnegative_int, help="timesteps; 0 = no checkpoints")
    p.add_argument("--output-dir")
    p.add_argument("--run-name")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into an existing run folder, removing its previous run's files "
        "(default: a new folder NAME_2, NAME_3 ...)",
    )
    p.add_argument("--torch-threads", type=positive_int)
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, choices=(0, 1, 2))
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


@dataclasses.dataclass(frozen=True)
class Plan:
    """What ``main`` will do, decided and checked before anything is written.

    Attributes:
        cfg: the config to train with.
        run_dir: the run folder to write.
        resume: the checkpoint to start from, or None for a fresh run.
        in_place: continue ``run_dir``'s interrupted run (its status, its curve).
        replace: ``--overwrite`` of a folder holding a previous run.
    """

    cfg: TrainConfig
    run_dir: Path
    resume: Path | None = None
    in_place: bool = False
    replace: bool = False


def run_dir_of(checkpoint: Path) -> Path:
    """The run directory of a checkpoint (``run/checkpoints/x.zip``) or a model (``run/x.zip``)."""
    parent = checkpoint.parent
    return parent.parent if parent.name == "checkpoints" else parent


def choose_run_dir(path: Path, overwrite: bool) -> tuple[Path, bool]:
    """The run folder for ``path`` by the output-folder rule, and whether it holds a run to
    replace (``--overwrite``). Creates nothing; ``CommandError`` if it cannot be written."""
    run_dir = output_dir(path, overwrite=overwrite, what="run folder (--output-dir/--run-name)")
    replace = overwrite and run_dir.is_dir() and any(run_dir.iterdir())
    if replace and not any((run_dir / name).exists() for name in (CONFIG_FILE, STATUS_FILE)):
        raise CommandError(
            f"--overwrite: {run_dir} holds files but no run (no {CONFIG_FILE}); "
            "not removing anything in it"
        )
    return run_dir, replace


def _load(path: Path | None, args: argparse.Namespace) -> TrainConfig:
    try:
        return load_config(path, args.overrides, flag_values(args))
    except ConfigError as e:
        raise CommandError(str(e)) from None


def plan_new_run(args: argparse.Namespace) -> Plan:
    """A fresh run: the config, and its folder by the output-folder rule."""
    cfg = _load(args.config, args)
    base = Path(cfg.output_dir) / (cfg.run_name or cfg.default_run_name)
    run_dir, replace = choose_run_dir(base, args.overwrite)
    return Plan(cfg, run_dir, replace=replace)


def _resumed_config(checkpoint: Path, args: argparse.Namespace) -> tuple[TrainConfig, TrainConfig]:
    """The saved config of the checkpoint's run and the config to resume with."""
    saved_path = run_dir_of(checkpoint) / CONFIG_FILE
    if not saved_path.is_file():
        raise CommandError(
            f"--resume {checkpoint}: no {CONFIG_FILE} in its run folder {saved_path.parent} "
            "(a checkpoint must stay in RUN/checkpoints/ to be resumed)"
        )
    try:
        saved = TrainConfig.from_dict(read_toml(saved_path), source=str(saved_path))
    except ConfigError as e:
        raise CommandError(str(e)) from None
    cfg = _load(saved_path, args)
    changed = [
        f.name
        for f in dataclasses.fields(TrainConfig)
        if getattr(cfg, f.name) != getattr(saved, f.name) and f.name not in RESUMABLE_CHANGES
    ]
    if changed:
        raise CommandError(
            f"--resume cannot change {changed} (only {list(RESUMABLE_CHANGES)}); "
            "start a new run instead"
        )
    return saved, cfg


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """The config ``args`` resolve to, for a fresh run or a resume (``--print-config``)."""
    if args.resume is None:
        return _load(args.config, args)
    read_checkpoint(args.resume)
    return _resumed_config(args.resume, args)[1]


def plan_resume(args: argparse.Namespace) -> Plan:
    """A resume: in place if the checkpoint is where its run was interrupted, else a branch.

    A branch goes beside its parent run as ``<parent>_from<T>`` (by the output-folder rule),
    unless ``--output-dir``/``--run-name`` say where.
    """
    checkpoint: Path = args.resume
    if args.config is not None:
        raise CommandError("--resume takes the config from the run folder; drop --config")
    timesteps = int(read_checkpoint(checkpoint)["num_timesteps"])
    saved, cfg = _resumed_config(checkpoint, args)
    if timesteps >= cfg.total_timesteps:
        raise CommandError(
            f"--resume {checkpoint}: already at {timesteps} timesteps, total_timesteps is "
            f"{cfg.total_timesteps}; pass a larger --total-timesteps to train on"
        )
    parent = run_dir_of(checkpoint)
    moved = (cfg.output_dir, cfg.run_name) != (saved.output_dir, saved.run_name)
    if not moved and can_continue_in_place(parent, checkpoint):
        check_writable(parent, what="run folder")
        return Plan(cfg, parent, resume=checkpoint, in_place=True)
    where = Path(cfg.output_dir) if cfg.output_dir != saved.output_dir else parent.parent
    name = (
        cfg.run_name
        if cfg.run_name != saved.run_name
        else f"{parent.resolve().name}_from{timesteps}"
    )
    run_dir, replace = choose_run_dir(where / name, args.overwrite)
    if replace and run_dir.resolve() == parent.resolve():
        raise CommandError(
            f"--overwrite {run_dir}: that is the run of the checkpoint being resumed; "
            "pick another --run-name"
        )
    return Plan(cfg, run_dir, resume=checkpoint, replace=replace)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), train; the exit status (see --help).

    Bad input raises ``CommandError`` (``swarm_env.cli.main`` prints it, exit 2).
    """
    args = build_parser().parse_args(argv)
    try:
        with SignalStop(armed=False):
            if args.print_config:
                print(resolve_config(args).to_toml(), end="")
                return 0
            plan = plan_resume(args) if args.resume is not None else plan_new_run(args)
            if plan.in_place:
                print(f"continuing the interrupted run in {plan.run_dir}")
            elif plan.resume is not None:
                print(
                    f"resuming {plan.resume} as a new run in {plan.run_dir} "
                    f"(its run {run_dir_of(plan.resume)} is left as it is)"
                )
            else:
                print(f"run directory: {plan.run_dir}")
            sys.stdout.flush()
            train(plan.cfg, plan.run_dir, plan.resume, in_place=plan.in_place, replace=plan.replace)
    except TrainingInterrupted as e:
        print(f"swarm-env train: {e}", file=sys.stderr)
        return e.exit_code
    return 0


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    raise SystemExit(cli_main(["train", *sys.argv[1:]]))
