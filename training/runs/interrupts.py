"""The one interrupt recorder of every backend: what a stop by SIGINT/SIGTERM writes to a
run's ``status.json`` and the message of the ``TrainingInterrupted`` it raises."""

from __future__ import annotations

import signal
from collections.abc import Callable
from pathlib import Path

from training.runs.folder import RunRecord, resume_command
from training.runs.signals import TrainingInterrupted


def interrupted(
    record: RunRecord, signum: int, timesteps: int, save: Callable[[], Path]
) -> TrainingInterrupted:
    """A first signal: ``save()`` a checkpoint where the run stopped and mark the run
    interrupted, with the command that resumes it; the exception to raise."""
    name = signal.Signals(signum).name
    path = save()
    command = resume_command(path)
    record.end_session("interrupted")
    record.write(state="interrupted", signal=name, resume_command=command)
    return TrainingInterrupted(
        signum,
        f"interrupted by {name} at {timesteps} timesteps; checkpoint {path}; "
        f"resume with: {command}",
        path,
    )


def forced(record: RunRecord, signum: int, timesteps: int, again: str) -> TrainingInterrupted:
    """A second signal: no save. Point at the latest checkpoint (which resumes as a branch),
    or, before the first one, at ``again``, the command that starts the run again."""
    name = signal.Signals(signum).name
    ckpt = record.checkpoint
    record.end_session("interrupted")
    if ckpt is None:
        record.write(state="interrupted", signal=name, timesteps=timesteps)
        return TrainingInterrupted(
            signum,
            f"stopped at once by a second {name} at {timesteps} timesteps, before any "
            f"checkpoint; start again with: {again}",
        )
    command = resume_command(ckpt)
    record.write(state="interrupted", signal=name, timesteps=timesteps, resume_command=command)
    saved = record.status.get("checkpoint_timesteps")
    at = f" ({saved} timesteps)" if saved is not None else ""
    return TrainingInterrupted(
        signum,
        f"stopped at once by a second {name} at {timesteps} timesteps, without saving; "
        f"latest checkpoint {ckpt}{at}; resume with: {command}",
        ckpt,
    )
