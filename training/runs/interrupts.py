"""The one interrupt recorder of every backend: what a stop by SIGINT/SIGTERM writes to a
run's ``status.json`` and the message of the ``TrainingInterrupted`` it raises."""

from __future__ import annotations

import signal
from collections.abc import Callable
from pathlib import Path

from training.runs.folder import RunRecord, first_line, resume_command, train_again_command
from training.runs.signals import SignalStop, TrainingInterrupted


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


def second_signal(
    record: RunRecord | None, signum: int, timesteps: int, run_dir: Path
) -> TrainingInterrupted:
    """A second signal (``ForcedStop``): before the run's record exists, nothing was
    trained in ``run_dir``; after, ``forced`` (the latest checkpoint, or train again)."""
    if record is None:
        name = signal.Signals(signum).name
        return TrainingInterrupted(
            signum, f"interrupted by {name} while making {run_dir}; nothing trained"
        )
    return forced(record, signum, timesteps, train_again_command(run_dir))


def failed(stop: SignalStop, record: RunRecord | None, timesteps: int, error: Exception) -> None:
    """A run that raised: hold off signals, and mark it failed, with the first line of the
    error, if its record exists (the caller re-raises)."""
    stop.hold()
    if record is not None:
        record.end_session("failed")
        record.write(state="failed", timesteps=timesteps, error=first_line(error))


def stop_if_signalled(
    stop: SignalStop, record: RunRecord, finished: bool, timesteps: int, save: Callable[[], Path]
) -> None:
    """After training: hold off signals; a run that ended on a first signal instead of
    finishing is checkpointed and marked interrupted (``interrupted``, raised)."""
    stop.hold()
    if not finished:
        assert stop.signum is not None
        raise interrupted(record, stop.signum, timesteps, save)
