"""``swarm-env train``: the command (flags, config, where the run goes) around ``training.trainer``.

Examples::

    swarm-env train --config configs/fig7_short.toml
    swarm-env train --scenario corridor --n-robots 10 --total-timesteps 200000 --seed 1
    swarm-env train --config configs/fig7_short.toml --set ppo.learning_rate=1e-4
    swarm-env train --resume runs/fig7_n20_s0/checkpoints/model_200000_steps.zip

The rules (docs/training.md has them in full; ``training.run_folder`` the folder's files):

- **Output folder.** ``output_dir/run_name`` if it is absent or empty, else the next free
  ``_2``, ``_3``... (``swarm_env.clitools.output_dir``, the rule of every command);
  ``--overwrite`` replaces the previous run's files in it instead.
- **Signals.** SIGINT (Ctrl-C) or SIGTERM stops at the next env step, saves a checkpoint,
  marks the run "interrupted" in ``status.json``, prints one line with the command that
  resumes it, and exits 130 (SIGTERM: 143). A second signal stops at once without saving
  (``training.signals``).
- **Resume.** ``--resume`` of the checkpoint an interrupted run stopped at continues that
  run in its folder (same TensorBoard curve). Any other checkpoint (an older one, one of a
  finished or crashed run) starts a new branch in a new folder, ``<run>_from<T>``: a
  resume never replaces a newer result.
- **Bad input** (config, folders, checkpoint) is one line and exit status 2, found before
  any folder is made.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm_env.clitools import (
    CommandError,
    Parser,
    check_writable,
    nonnegative_int,
    positive_int,
)
from training.checkpoints import read_checkpoint
from training.config import ConfigError, TrainConfig, load_config
from training.run_folder import (
    CONFIG_FILE,
    can_continue_in_place,
    choose_run_dir,
    run_dir_of,
)
from training.signals import SignalStop, TrainingInterrupted
from training.trainer import train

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
        saved = load_config(saved_path)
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
