"""Checks that ``swarm-env run``, ``reproduce`` and ``sweep`` make before they start work.

Each command validates all of its input, and finds where it will write, before it runs a
single episode, so that a bad input costs nothing and leaves nothing behind (the rules are
in ``swarm_env.clitools``). A failed check raises ``CommandError`` with one line naming the
input.
"""

from __future__ import annotations

import importlib.util
from typing import Any

from swarm_env.clitools import CommandError
from swarm_env.params import FlockingParams


def env_params(kwargs: dict[str, Any], what: str = "") -> FlockingParams:
    """``FlockingParams`` of ``kwargs``; its ``ValueError``/``TypeError`` as ``CommandError``.

    ``what`` (e.g. ``"--env"``, ``"scenario fig9"``) says where the values came from when
    the parameter's name alone would not.
    """
    try:
        return FlockingParams.from_kwargs(**kwargs)
    except (TypeError, ValueError) as e:
        raise CommandError(f"{what}: {e}" if what else str(e)) from None


def check_video_backend(kind: str) -> None:
    """``CommandError`` if ``--video mp4`` is asked for without imageio-ffmpeg installed."""
    if kind == "mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise CommandError(
            "--video mp4 needs imageio-ffmpeg (pip install 'swarm_env[video]'); or use --video gif"
        )
