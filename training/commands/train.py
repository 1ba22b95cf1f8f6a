"""``swarm-env train``: the command (flags, config, where the run goes) around the trainers.

Examples::

    swarm-env train --config configs/fig7_short.toml
    swarm-env train --scenario corridor --n-robots 10 --total-timesteps 200000 --seed 1
    swarm-env train --config configs/fig7_short.toml --set ppo.learning_rate=1e-4
    swarm-env train --resume runs/fig7_n20_s0/checkpoints/model_200000_steps.zip
    swarm-env train --config configs/fig7_short.toml --seeds 0 1 2 --jobs 2
    swarm-env train --backend rllib --n-robots 10 --total-timesteps 200000
    swarm-env train --backend rllib --num-env-runners 4 --ray-address HEAD_IP:6379

The rules (docs/training.md has them in full; ``training.runs.folder`` the folder's files):

- **Output folder.** ``output_dir/run_name`` if it is absent or empty, else the next free
  ``_2``, ``_3``... (``swarm_env.clitools.output_dir``, the rule of every command);
  ``--overwrite`` replaces the previous run's files in it instead.
- **Signals.** SIGINT (Ctrl-C) or SIGTERM stops at the next env step, saves a checkpoint,
  marks the run "interrupted" in ``status.json``, prints one line with the command that
  resumes it, and exits 130 (SIGTERM: 143). A second signal stops at once without saving
  (``training.runs.signals``).
- **Resume.** ``--resume`` of the checkpoint an interrupted run stopped at continues that
  run in its folder (same TensorBoard curve). Any other checkpoint (an older one, one of a
  finished or crashed run) starts a new branch in a new folder, ``<run>_from<T>``: a
  resume never replaces a newer result.
- **Bad input** (config, folders, checkpoint) is one line and exit status 2, found before
  any folder is made.
- **Several seeds.** ``--seeds 0 1 2`` trains each seed in the folder its single-seed run
  would have: the automatic name (it holds the seed) or ``run_name`` + ``_s{seed}``, by the
  output-folder rule. One after another in this process, or with ``--jobs J`` up to J at
  once, each a child ``python -m training.commands.train ... --seed S`` (its output prefixed
  ``[seed S]``, no progress bar). Every seed's folder is checked before the first starts; a
  failing seed does not stop the others; a summary names each seed's outcome and folder.
  Exit status: 0 if every seed finished, 1 if one failed, 130 / 143 if stopped by a signal.
  Ctrl-C (or SIGTERM) stops the children as it stops one run: each saves a checkpoint, and
  no further seed starts; a second signal stops them at once.
- **Backends.** ``--backend sb3`` (the default, ``training.sb3.trainer``) or ``--backend rllib``
  (RLlib PPO on Ray, ``training.rllib``; its checkpoints are folders
  ``checkpoints/rllib_<T>_steps/``, a signal stops it at the end of the current PPO
  iteration). ``--num-env-runners``, ``--rllib-policies`` and ``--ray-address`` apply to
  RLlib only and are refused with SB3.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import IO, Any

from swarm_env.clitools import (
    CommandError,
    Parser,
    check_writable,
    claims_env,
    distinct,
    nonnegative_int,
    positive_int,
)
from training.runs.backends import BACKENDS, backend_of_checkpoint, get_backend
from training.runs.config import ConfigError, TrainConfig, load_config
from training.runs.folder import (
    CONFIG_FILE,
    RESUMABLE_CHANGES,
    RESUMABLE_RLLIB_CHANGES,
    STATUS_FILE,
    choose_run_dir,
    claim_in_place,
    config_digest,
    read_status,
    run_dir_of,
)
from training.runs.signals import STOP_SIGNALS, SignalStop, TrainingInterrupted

# The flags that apply to --backend rllib only.
RLLIB_FLAGS = {
    "num_env_runners": "--num-env-runners",
    "rllib_policies": "--rllib-policies",
    "ray_address": "--ray-address",
}


def build_parser() -> argparse.ArgumentParser:
    """The ``swarm-env train`` flags (each named flag is a shortcut for one ``--set``)."""
    p = Parser(
        prog="swarm-env train",
        description="Train a shared PPO policy for every robot (CPU): SB3 on FlockingVecEnv, "
        "or RLlib on Ray (--backend rllib).",
        epilog=(
            "Precedence: defaults < --config file < --set and the named flags. Exit status: "
            "0 finished; 1 a seed of --seeds failed; 2 bad input (nothing written); 130 / 143 "
            "stopped by SIGINT / SIGTERM (a checkpoint saved, the run marked interrupted in "
            "status.json)."
        ),
    )
    _add_run_flags(p)
    _add_config_flags(p)
    _add_backend_flags(p)
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    return p


def _add_run_flags(p: argparse.ArgumentParser) -> None:
    """What to train from: the config, its overrides, a checkpoint, the seeds."""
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
        metavar="CHECKPOINT",
        help="continue from a checkpoint (SB3: model_<T>_steps.zip; RLlib: the folder "
        "rllib_<T>_steps): in place if its run was interrupted there, else as a new run "
        "<run>_from<T> beside it",
    )
    p.add_argument("--seed", type=nonnegative_int, help="the run's seed (default 0)")
    p.add_argument(
        "--seeds",
        nargs="+",
        type=nonnegative_int,
        metavar="SEED",
        help="train each seed in its own run folder (NAME_s{seed}, or the automatic name)",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        metavar="J",
        help="with --seeds: run up to J seeds at once, each in its own process (default 1)",
    )


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    """Shortcuts for one config key each (``FLAG_KEYS``)."""
    p.add_argument("--total-timesteps", type=positive_int, help="robot-steps to train to")
    p.add_argument("--n-worlds", type=positive_int, help="worlds stepped side by side")
    p.add_argument("--scenario", help="open, fig7, fig9 or corridor")
    p.add_argument("--n-robots", type=positive_int, help="robots per world")
    p.add_argument("--max-cycles", type=positive_int, help="steps per episode")
    p.add_argument("--checkpoint-every", type=nonnegative_int, help="timesteps; 0 = no checkpoints")
    p.add_argument("--output-dir", help="the folder of the run folders (default runs)")
    p.add_argument("--run-name", help="the run folder's name (default SCENARIO_nN_sSEED)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into an existing run folder, removing its previous run's files "
        "(default: a new folder NAME_2, NAME_3 ...)",
    )
    p.add_argument("--torch-threads", type=positive_int, help="torch threads (default 1)")
    p.add_argument("--no-progress-bar", action="store_true", help="no tqdm bar")
    p.add_argument("--verbose", type=int, choices=(0, 1, 2), help="SB3's verbosity")


def _add_backend_flags(p: argparse.ArgumentParser) -> None:
    """The backend and the flags of the RLlib backend (``RLLIB_FLAGS``)."""
    p.add_argument(
        "--backend",
        choices=tuple(BACKENDS),
        help="sb3 (Stable-Baselines3, the default) or rllib (RLlib PPO on Ray, pip install "
        "'swarm-env[rllib]')",
    )
    p.add_argument(
        "--num-env-runners",
        type=nonnegative_int,
        metavar="N",
        help="rllib: remote env runners sampling in parallel, one CPU each (default 0: "
        "sample in this process)",
    )
    p.add_argument(
        "--rllib-policies",
        choices=("shared", "independent"),
        help="rllib: one module for every robot (shared, the default) or one per robot",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="rllib: the Ray cluster to run on (ray start --head prints it; default: a "
        "local Ray started for the run)",
    )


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
    "backend": "backend",
    "num_env_runners": "rllib.num_env_runners",
    "rllib_policies": "rllib.policies",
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


def _load(path: Path | None, args: argparse.Namespace) -> TrainConfig:
    """The config of ``path``, ``--set`` and the flags; ``CommandError`` (one line) for a
    mistake, an RLlib flag with the SB3 backend, or ``--backend rllib`` without Ray."""
    given = [f for attr, f in RLLIB_FLAGS.items() if getattr(args, attr, None) is not None]
    try:
        if given and args.backend != "rllib":  # the backend without the RLlib flags
            values = {k: v for k, v in flag_values(args).items() if not k.startswith("rllib.")}
            backend = load_config(path, args.overrides, values).backend
            if backend != "rllib":
                raise CommandError(
                    f"{given[0]} applies to --backend rllib only (this run's backend is "
                    f"{backend!r})"
                )
        cfg = load_config(path, args.overrides, flag_values(args))
    except ConfigError as e:
        raise CommandError(str(e)) from None
    get_backend(cfg.backend).require()
    return cfg


def plan_new_run(args: argparse.Namespace) -> Plan:
    """A fresh run: the config, and its folder by the output-folder rule."""
    cfg = _load(args.config, args)
    base = Path(cfg.output_dir) / (cfg.run_name or cfg.default_run_name)
    run_dir, replace = choose_run_dir(base, args.overwrite)
    return Plan(cfg, run_dir, replace=replace)


def _resumed_config(
    checkpoint: Path, args: argparse.Namespace
) -> tuple[TrainConfig, TrainConfig, str]:
    """The saved config of the checkpoint's run, the config to resume with, and a warning
    to print if the resume goes ahead (``check_started_config``)."""
    saved_path = run_dir_of(checkpoint) / CONFIG_FILE
    if not saved_path.is_file():
        raise CommandError(
            f"--resume {checkpoint}: no {CONFIG_FILE} in its run folder {saved_path.parent} "
            "(a checkpoint must stay in RUN/checkpoints/ to be resumed)"
        )
    try:
        saved = load_config(saved_path)
    except ConfigError as e:
        raise CommandError(str(e)) from None
    warning = check_started_config(checkpoint, saved_path, saved)
    cfg = _load(saved_path, args)
    changed = [
        f.name
        for f in dataclasses.fields(TrainConfig)
        if getattr(cfg, f.name) != getattr(saved, f.name)
        and f.name not in RESUMABLE_CHANGES
        and f.name != "rllib"
    ]
    changed += [
        f"rllib.{f.name}"
        for f in dataclasses.fields(cfg.rllib)
        if getattr(cfg.rllib, f.name) != getattr(saved.rllib, f.name)
        and f.name not in RESUMABLE_RLLIB_CHANGES
    ]
    if changed:
        allowed = [*RESUMABLE_CHANGES, *(f"rllib.{k}" for k in RESUMABLE_RLLIB_CHANGES)]
        raise CommandError(
            f"--resume cannot change {changed} (only {allowed}); start a new run instead"
        )
    kind = backend_of_checkpoint(checkpoint)
    if saved.backend != kind.name:
        raise CommandError(
            f"--resume {checkpoint}: {kind.article} checkpoint, "
            f"but its run's {CONFIG_FILE} says backend = {saved.backend!r}"
        )
    return saved, cfg, warning


def check_started_config(checkpoint: Path, saved_path: Path, saved: TrainConfig) -> str:
    """``CommandError`` if the run's ``config.toml`` is not the config the run started with
    (its digest in ``status.json``, ``training.runs.folder.config_digest``): a resume would
    train a different experiment under the old one's name. A run whose ``status.json``
    records no digest (one started before digests were kept) can be checked against
    nothing: returns the warning to print once the resume is planned ("" if none). A folder
    with no ``status.json`` at all was not left by ``swarm-env train`` as it is, and is not
    checked."""
    status = read_status(saved_path.parent)
    if status is None:
        return ""
    recorded = status.get("config_digest")
    if not isinstance(recorded, str):
        return (
            f"swarm-env train: warning: --resume {checkpoint}: its run's {STATUS_FILE} records "
            f"no config digest (a run from before they were kept), so {saved_path} cannot be "
            "checked against the config the run started with; resuming with it as it is"
        )
    if recorded == config_digest(saved):
        return ""
    how = get_backend(saved.backend).branch_command(saved_path, checkpoint)
    raise CommandError(
        f"--resume {checkpoint}: {saved_path} was edited since the run started (it does not "
        f"match the config_digest in {STATUS_FILE}); a resume continues the run as it "
        f"started, so put the file back, or train the edited config as a new run: {how}"
    )


def checkpoint_timesteps(path: Path) -> int:
    """The timesteps of a checkpoint to resume, read by the backend whose checkpoints look
    like ``path`` (an SB3 zip, an RLlib folder); ``CommandError`` naming the file."""
    return backend_of_checkpoint(path).checkpoint_timesteps(path)


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """The config ``args`` resolve to, for a fresh run or a resume (``--print-config``)."""
    if args.resume is None:
        return _load(args.config, args)
    checkpoint_timesteps(args.resume)
    return _resumed_config(args.resume, args)[1]


def plan_resume(args: argparse.Namespace) -> Plan:
    """A resume: in place if the checkpoint is where its run was interrupted, else a branch.

    A branch goes beside its parent run as ``<parent>_from<T>`` (by the output-folder rule),
    unless ``--output-dir``/``--run-name`` say where.
    """
    checkpoint: Path = args.resume
    if args.config is not None:
        raise CommandError("--resume takes the config from the run folder; drop --config")
    timesteps = checkpoint_timesteps(checkpoint)
    saved, cfg, warning = _resumed_config(checkpoint, args)
    if timesteps >= cfg.total_timesteps:
        raise CommandError(
            f"--resume {checkpoint}: already at {timesteps} timesteps, total_timesteps is "
            f"{cfg.total_timesteps}; pass a larger --total-timesteps to train on"
        )
    parent = run_dir_of(checkpoint)
    moved = (cfg.output_dir, cfg.run_name) != (saved.output_dir, saved.run_name)
    if not moved and claim_in_place(parent, checkpoint):
        check_writable(parent, what="run folder")
        _warn(warning)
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
    _warn(warning)
    return Plan(cfg, run_dir, resume=checkpoint, replace=replace)


def _warn(warning: str) -> None:
    if warning:
        print(warning, file=sys.stderr)


# ---- several seeds ---------------------------------------------------------------------------
@dataclasses.dataclass
class SeedRun:
    """One seed of ``--seeds``: its plan, and how it ended.

    ``outcome`` is "not started", "finished", "failed" or "interrupted"; ``detail`` the
    error or stop message, if any; ``signum`` the signal that stopped it.
    """

    seed: int
    plan: Plan
    args: argparse.Namespace
    outcome: str = "not started"
    detail: str = ""
    signum: int | None = None


def seed_args(args: argparse.Namespace, seed: int) -> argparse.Namespace:
    """The arguments of ``--seeds``' run of ``seed`` as a single-seed run: ``--seed S``, and
    a ``run_name`` (from the config, ``--set`` or ``--run-name``) suffixed ``_s{S}``; the
    automatic name already holds the seed."""
    one = argparse.Namespace(**{**vars(args), "seed": seed, "seeds": None, "jobs": None})
    cfg = _load(args.config, one)
    if cfg.run_name:
        one.run_name = f"{cfg.run_name}_s{seed}"
    return one


def plan_seeds(args: argparse.Namespace) -> list[SeedRun]:
    """Every seed's plan, each checked (config, folder) before any seed starts."""
    if args.seed is not None:
        raise CommandError("--seeds and --seed: give one of them")
    if args.resume is not None:
        raise CommandError("--seeds starts new runs; --resume continues one: give one of them")
    if args.print_config:
        raise CommandError("--print-config prints one run's config: use --seed, not --seeds")
    seeds = distinct(args.seeds, "--seeds")
    runs = []
    for seed in seeds:
        one = seed_args(args, seed)
        runs.append(SeedRun(seed, plan_new_run(one), one))
    folders = [r.plan.run_dir.resolve() for r in runs]
    for i, folder in enumerate(folders):
        if folder in folders[:i]:
            raise CommandError(
                f"--seeds: seeds {runs[folders.index(folder)].seed} and "
                f"{runs[i].seed} would both train in {runs[i].plan.run_dir}"
            )
    return runs


def train_one_after_another(runs: Sequence[SeedRun]) -> int | None:
    """Train each seed in this process in turn; a failure is reported and the next seed
    starts; a signal stops this seed (checkpointed) and starts no further one. Returns the
    signal that stopped them, or None."""
    with SignalStop(armed=False):  # between two seeds too: a signal starts no further one
        for r in runs:
            try:
                print(f"seed {r.seed}: run directory: {r.plan.run_dir}", flush=True)
                run_plan(r.plan, r.args.ray_address)
            except TrainingInterrupted as e:
                r.outcome, r.detail, r.signum = "interrupted", str(e), e.signum
                print(f"swarm-env train: seed {r.seed}: {e}", file=sys.stderr)
                return e.signum
            except Exception as e:
                traceback.print_exc()
                r.outcome, r.detail = "failed", f"{type(e).__name__}: {e}"
                print(f"swarm-env train: seed {r.seed} failed: {r.detail}", file=sys.stderr)
                continue
            r.outcome = "finished"
    return None


def child_command(run: SeedRun) -> list[str]:
    """The command that trains ``run`` as a single-seed run (``python -m training.commands.train``),
    with every flag of the parent's command line and no progress bar."""
    a = run.args
    argv = [sys.executable, "-m", "training.commands.train"]
    if a.config is not None:
        argv.append(f"--config={a.config}")
    argv += [f"--set={item}" for item in a.overrides]
    for attr in FLAG_KEYS:
        value = getattr(a, attr)
        if value is not None:
            argv.append(f"--{attr.replace('_', '-')}={value}")
    if a.ray_address is not None:
        argv.append(f"--ray-address={a.ray_address}")
    if a.overwrite:
        argv.append("--overwrite")
    argv.append("--no-progress-bar")  # several bars at once would garble each other
    return argv


def child_env(run: SeedRun) -> dict[str, str]:
    """The environment of ``run``'s child: ours, one BLAS thread per torch thread, and this
    process's claim on the run folder it chose, which the child takes over
    (``swarm_env.clitools.claims_env``; a stranger would take ``NAME_2``)."""
    env = dict(os.environ)
    # One thread per child for BLAS too, as torch_threads does for torch.
    env.setdefault("OMP_NUM_THREADS", str(run.plan.cfg.torch_threads))
    env.update(claims_env([run.plan.run_dir]))
    return env


_OUTPUT = threading.Lock()  # one child's line at a time, never two run into each other


def _pump(stream: IO[str], prefix: str, run: SeedRun) -> None:
    """Copy a child's output to ours line by line, prefixed; keep its last line."""
    for line in stream:
        text = line.rstrip("\n")
        if text:
            run.detail = text
        with _OUTPUT:
            sys.stdout.write(f"{prefix}{text}\n")
            sys.stdout.flush()


def train_in_parallel(runs: Sequence[SeedRun], jobs: int) -> int | None:
    """Train the seeds as child processes, up to ``jobs`` at once.

    The children run in their own sessions, so a Ctrl-C at the terminal reaches this process
    only; it passes each signal on to every running child once (the first makes each save a
    checkpoint and stop, a second stops them at once: ``training.runs.signals``) and starts no
    further seed. Returns the first signal received, or None.
    """
    pending = list(runs)
    running: dict[subprocess.Popen[str], tuple[SeedRun, threading.Thread]] = {}
    stop: list[int] = []  # the signals received, in order
    sent: dict[subprocess.Popen[str], int] = {}  # how many of them each child was sent

    def record(signum: int, frame: FrameType | None) -> None:
        # Only recorded here; the loop below passes it on (a handler that touched `running`
        # could meet it half-changed, and miss a child being started).
        stop.append(signum)

    previous = {}
    for sig in STOP_SIGNALS:
        # An ignored signal stays ignored, here and (inherited) in the children.
        if signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, record)
    try:
        while running or (pending and not stop):
            while pending and len(running) < jobs and not stop:
                r = pending.pop(0)
                env = child_env(r)
                cmd = child_command(r)
                shown = shlex.join(["python", *cmd[1:]])
                with _OUTPUT:
                    print(f"seed {r.seed}: run directory: {r.plan.run_dir}; command: {shown}")
                proc = subprocess.Popen(
                    cmd,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    env=env,
                    start_new_session=True,
                )
                assert proc.stdout is not None
                pump = threading.Thread(
                    target=_pump, args=(proc.stdout, f"[seed {r.seed}] ", r), daemon=True
                )
                pump.start()
                running[proc] = (r, pump)
                sent[proc] = 0  # one started as a signal came in is sent it too
            for proc in running:
                while sent[proc] < len(stop) and proc.poll() is None:
                    proc.send_signal(stop[sent[proc]])
                    sent[proc] += 1
            for proc in [q for q in running if q.poll() is not None]:
                r, pump = running.pop(proc)
                pump.join()
                _record_exit(r, proc.returncode)
            time.sleep(0.05)
    finally:
        for proc in running:  # this process failed: stop the children it supervised
            if proc.poll() is None:
                proc.terminate()
                proc.wait()
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
    return stop[0] if stop else None


def _record_exit(run: SeedRun, code: int) -> None:
    """A child's outcome from its exit status (``main``'s: 0, 1, 2, 128 + signal)."""
    if code == 0:
        run.outcome, run.detail = "finished", ""
    elif -code in STOP_SIGNALS or code - 128 in STOP_SIGNALS:
        run.outcome, run.signum = "interrupted", -code if code < 0 else code - 128
    elif code < 0:  # killed by another signal (SIGKILL from the OOM killer...): no checkpoint
        run.outcome = "failed"
        run.detail = f"killed by {signal.Signals(-code).name}: {run.detail}"
    else:
        run.outcome = "failed"
        run.detail = f"exit status {code}: {run.detail}"


def summary(runs: Sequence[SeedRun]) -> str:
    """One line per seed: its outcome and folder (and what to do with an unfinished one)."""
    counts = {o: sum(r.outcome == o for r in runs) for o in dict.fromkeys(r.outcome for r in runs)}
    head = ", ".join(f"{n} {o}" for o, n in counts.items())
    lines = [f"seeds {' '.join(str(r.seed) for r in runs)}: {head}"]
    for r in runs:
        line = f"  seed {r.seed}: {r.outcome:<11}  {r.plan.run_dir}"
        status = read_status(r.plan.run_dir) if r.outcome != "not started" else None
        if r.outcome == "interrupted" and status and status.get("resume_command"):
            line += f"  resume with: {status['resume_command']}"
        elif r.outcome == "interrupted" and not status:
            line += "  (stopped before training started; nothing written)"
        elif r.outcome == "failed":
            line += f"  ({r.detail})"
        lines.append(line)
    return "\n".join(lines)


def exit_status(runs: Sequence[SeedRun], stopped_by: int | None) -> int:
    """128 + the signal if one stopped the seeds, else 1 if a seed did not finish (failed,
    or stopped by a signal sent to it alone), else 0."""
    if stopped_by is not None:
        return 128 + stopped_by
    return 0 if all(r.outcome == "finished" for r in runs) else 1


def main_seeds(args: argparse.Namespace) -> int:
    """``--seeds``: plan every seed, train them, print the summary; the exit status."""
    try:
        with SignalStop(armed=False):
            runs = plan_seeds(args)
    except TrainingInterrupted as e:
        print(f"swarm-env train: {e}", file=sys.stderr)
        return e.exit_code
    jobs = args.jobs or 1
    try:
        stopped_by = train_one_after_another(runs) if jobs == 1 else train_in_parallel(runs, jobs)
    finally:  # the summary, even if this process itself fails
        print(summary(runs), flush=True)
    return exit_status(runs, stopped_by)


def run_plan(plan: Plan, ray_address: str | None = None) -> None:
    """Train ``plan`` with its config's backend (``training.runs.backends``)."""
    print(f"budget: {plan.cfg.budget()}", flush=True)
    get_backend(plan.cfg.backend).train(
        plan.cfg,
        plan.run_dir,
        plan.resume,
        in_place=plan.in_place,
        replace=plan.replace,
        ray_address=ray_address,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), train; the exit status (see --help).

    Bad input raises ``CommandError`` (``swarm_env.cli.main`` prints it, exit 2).
    """
    args = build_parser().parse_args(argv)
    if args.seeds is not None:
        return main_seeds(args)
    if args.jobs is not None:
        raise CommandError("--jobs runs several --seeds at once: give --seeds")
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
            run_plan(plan, args.ray_address)
    except TrainingInterrupted as e:
        print(f"swarm-env train: {e}", file=sys.stderr)
        return e.exit_code
    return 0


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    raise SystemExit(cli_main(["train", *sys.argv[1:]]))
