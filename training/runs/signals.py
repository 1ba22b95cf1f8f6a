"""SIGINT and SIGTERM during ``swarm-env train``: stop cleanly, or at once on a second one.

``SignalStop`` catches the signals; ``training.sb3.callbacks.StopOnSignal`` ends ``learn()`` at
the next env step; ``training.sb3.trainer`` then saves a checkpoint, marks the run interrupted
and raises ``TrainingInterrupted``, whose message and exit code ``training.commands.train.main``
prints and returns.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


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


class ForcedStop(Exception):
    """A second signal: stop at once, wherever training is."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class SignalStop:
    """Catches SIGINT and SIGTERM while active (a context manager; main thread only; a
    signal the process was started ignoring stays ignored).

    Armed (training is running): the first signal is recorded, and ``StopOnSignal`` ends
    ``learn()`` at the next env step, so the checkpoint holds a consistent model; a second
    one raises ``ForcedStop`` at once, for a user who will not wait for a gradient phase;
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
            raise ForcedStop(signum)
