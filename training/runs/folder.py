"""A training run's folder: its files, its ``status.json``, and which folder a run goes to.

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

Every file here is written atomically. This module imports neither torch nor SB3, so that
``swarm-env evaluate`` can read a run's status without them.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shlex
import shutil
import zipfile
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm_env.clitools import CommandError, claim, output_dir, release
from training.runs.config import TrainConfig

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

STATUS_FILE = "status.json"
CONFIG_FILE = "config.toml"
MODEL_FILE = "model.zip"
CHECKPOINTS = "checkpoints"
# What a previous run leaves in its folder: --overwrite removes these and nothing else.
# The RLlib backend's final model folder and per-iteration log are among them (training.rllib).
RUN_FILES = (
    CONFIG_FILE,
    STATUS_FILE,
    MODEL_FILE,
    CHECKPOINTS,
    "tb",
    "rllib_model",
    "progress.jsonl",
)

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
# Keys of the [rllib] table a resumed run may change: how many env runners sample is where
# the run goes, not what it learns.
RESUMABLE_RLLIB_CHANGES = ("num_env_runners",)


def first_line(e: BaseException) -> str:
    """``"Type: first line of its message"``: an exception as one line of a message."""
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


EMBEDDED_KEY = "swarm_env_config"
"""The model attribute, saved in the zip's ``data``, that holds the run's training config."""


def embedded_config(model_path: Path) -> dict[str, Any] | None:
    """The training config a model zip of ``swarm-env train`` carries (the trainer sets
    ``model.swarm_env_config``, which SB3 saves with the model), read from the zip's
    ``data`` without loading the model; None for a zip without one (every model trained
    before it was added) or a file that is not such a zip."""
    try:
        with zipfile.ZipFile(model_path) as z:
            data = json.loads(z.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    config = data.get(EMBEDDED_KEY) if isinstance(data, dict) else None
    return config if isinstance(config, dict) else None


def config_digest(cfg: TrainConfig) -> str:
    """``sha256:HEX`` of what a run is: its config without the keys a resume may change
    (``RESUMABLE_CHANGES``). ``status.json`` keeps the digest of the config a run started
    with, so that a resume finds an edited ``config.toml`` (``check_config_digest``)."""
    data = cfg.to_dict()
    for key in RESUMABLE_CHANGES:
        data.pop(key, None)
    for key in RESUMABLE_RLLIB_CHANGES:
        data["rllib"].pop(key, None)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()


def now() -> str:
    """The time in UTC, as ``status.json`` holds it."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader (or a kill) sees the old file or the new.

    A checkpoint or status cut short by a signal or a crash would look valid by its name.
    """
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def model_bytes(model: BaseAlgorithm) -> bytes:
    """``model.save`` into memory, for ``atomic_write``."""
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def checkpoint_path(run_dir: Path, timesteps: int) -> Path:
    """``run_dir/checkpoints/model_<T>_steps.zip`` (SB3's ``CheckpointCallback`` names)."""
    return run_dir / CHECKPOINTS / f"model_{timesteps}_steps.zip"


def resume_command(checkpoint: Path) -> str:
    """The command that resumes from ``checkpoint``, quoted for a POSIX shell."""
    return f"swarm-env train --resume {shlex.quote(str(checkpoint))}"


def train_again_command(run_dir: Path) -> str:
    """The command that trains ``run_dir``'s config again from the start."""
    return f"swarm-env train --config {shlex.quote(str(run_dir / CONFIG_FILE))}"


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """The run folder's ``status.json``, or None if it has none (or not a readable one)."""
    try:
        data = json.loads((run_dir / STATUS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def run_dir_of(checkpoint: Path) -> Path:
    """The run directory of a checkpoint (``run/checkpoints/x.zip``) or a model (``run/x.zip``)."""
    parent = checkpoint.parent
    return parent.parent if parent.name == CHECKPOINTS else parent


class RunRecord:
    """A run folder's ``status.json`` and the checkpoints it names, kept up to date.

    Every write is atomic. ``status`` holds ``state``, ``timesteps`` (trained so far),
    ``total_timesteps``, ``checkpoint`` and ``checkpoint_timesteps`` (the latest checkpoint,
    relative to the run folder), ``model`` (``model.zip`` once finished), ``resumed_from``
    (the checkpoint a branch started from), ``signal`` and ``resume_command`` (when
    interrupted), ``error`` (when failed), ``sessions`` (one entry per process that trained
    the run: its start and end timesteps and how it ended), ``config_digest`` (of the config
    the run started with, ``config_digest``), ``pid`` and ``updated``.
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
            "config_digest": config_digest(cfg),
            "sessions": [],
        }
        # A run from before digests were kept gets one when it is resumed in place (the
        # resume warned that its config.toml could not be checked).
        status.setdefault("config_digest", config_digest(cfg))
        status.update(
            state="running",
            total_timesteps=cfg.total_timesteps,
            signal=None,
            resume_command=None,
            error=None,
            pid=os.getpid(),
        )
        session: dict[str, Any] = {"started": now(), "start_timesteps": timesteps}
        if in_place and resume is not None:
            session["resumed_from"] = os.path.relpath(resume.resolve(), run_dir.resolve())
        status["sessions"].append(session)
        record = cls(run_dir, status)
        record.write()
        return record

    def write(self, **fields: Any) -> None:
        """Update ``fields`` and rewrite ``status.json``."""
        self.status.update(fields, updated=now())
        self.status["sessions"][-1]["end_timesteps"] = self.status["timesteps"]
        text = json.dumps(self.status, indent=2) + "\n"
        atomic_write(self.run_dir / STATUS_FILE, text.encode("utf-8"))

    def end_session(self, outcome: str) -> None:
        """Close this process's entry in ``sessions``: "finished", "interrupted", "failed"."""
        self.status["sessions"][-1].update(outcome=outcome, ended=now())

    def save_checkpoint(self, model: BaseAlgorithm) -> Path:
        """Save ``checkpoint_path(run_dir, model.num_timesteps)`` and name it in the status."""
        path = checkpoint_path(self.run_dir, model.num_timesteps)
        path.parent.mkdir(exist_ok=True)
        atomic_write(path, model_bytes(model))
        self.write(
            timesteps=model.num_timesteps,
            checkpoint=str(path.relative_to(self.run_dir)),
            checkpoint_timesteps=model.num_timesteps,
        )
        return path

    @property
    def checkpoint(self) -> Path | None:
        """The latest checkpoint the status names, or None."""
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


def choose_run_dir(path: Path, overwrite: bool) -> tuple[Path, bool]:
    """The run folder for ``path`` by the output-folder rule, claimed for this process until
    it ends (``swarm_env.clitools.output_dir``: a second ``train`` started at the same time
    takes ``NAME_2``), and whether it holds a run to replace (``--overwrite``, refused while
    another process trains in it). Creates nothing; ``CommandError`` if it cannot be
    written."""
    run_dir = output_dir(
        path, overwrite=overwrite, what="run folder (--output-dir/--run-name)", hold=True
    )
    replace = overwrite and run_dir.is_dir() and any(run_dir.iterdir())
    if replace and not any((run_dir / name).exists() for name in (CONFIG_FILE, STATUS_FILE)):
        release(run_dir)
        raise CommandError(
            f"--overwrite: {run_dir} holds files but no run (no {CONFIG_FILE}); "
            "not removing anything in it"
        )
    return run_dir, replace


def claim_in_place(run_dir: Path, checkpoint: Path) -> bool:
    """Claim ``run_dir`` to continue its interrupted run from ``checkpoint`` in place, and
    say whether that still holds once claimed (``can_continue_in_place``; two resumes of
    one checkpoint started together: the second is refused). ``CommandError`` if another
    process holds the folder."""
    if not can_continue_in_place(run_dir, checkpoint):
        return False
    claim(run_dir, what=f"--resume {checkpoint}: its run folder")
    if can_continue_in_place(run_dir, checkpoint):
        return True
    release(run_dir)
    return False


def open_run_dir(run_dir: Path, cfg: TrainConfig, replace: bool, in_place: bool) -> None:
    """Create the run folder (or clear a previous run's files, for --overwrite); config."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if replace and not in_place:
        for name in RUN_FILES:
            old = run_dir / name
            if old.is_dir():
                shutil.rmtree(old)
            elif old.exists():
                old.unlink()
    atomic_write(run_dir / CONFIG_FILE, cfg.to_toml().encode("utf-8"))
