"""Shared test setup: headless rendering, no display needed."""

from __future__ import annotations

import os
import sys
from typing import Any

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def no_episodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the evaluation harness runs an episode: bad inputs must be found
    first."""
    from training import evaluate as ev

    def run_episode(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("an episode ran before the bad input was found")

    # Patched where evaluate_policies looks it up, wherever that function lives.
    monkeypatch.setattr(sys.modules[ev.evaluate_policies.__module__], "run_episode", run_episode)
