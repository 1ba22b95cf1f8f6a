"""Shared test setup: headless rendering, no display needed."""

from __future__ import annotations

import os
import signal
import sys
from typing import Any

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

# A shell without job control starts its background commands with SIGINT ignored, and an
# ignored signal stays ignored in every process they start: the tests of Ctrl-C (a run
# stopped with a checkpoint) would then see no signal at all. Python's own handler is put
# back here, so that the suite tests the same thing from a terminal, a CI runner or
# `nohup ... &`; the processes the tests start get the default disposition again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def no_episodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the evaluation harness runs an episode: bad inputs must be found
    first."""
    from training import evaluation as ev

    def run_episode(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("an episode ran before the bad input was found")

    # Patched where evaluate_policies looks it up, wherever that function lives.
    monkeypatch.setattr(sys.modules[ev.evaluate_policies.__module__], "run_episode", run_episode)
