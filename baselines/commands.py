"""Checks that ``swarm-env run``, ``reproduce`` and ``sweep`` make before they start work.

Each command validates all of its input, and finds where it will write, before it runs a
single episode, so that a bad input costs nothing and leaves nothing behind (the rules are
in ``swarm_env.clitools``). A failed check raises ``CommandError`` with one line naming the
input.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from swarm_env.clitools import CommandError
from swarm_env.params import FlockingParams

T = TypeVar("T")


def env_params(kwargs: dict[str, Any], what: str = "") -> FlockingParams:
    """``FlockingParams`` of ``kwargs``; its ``ValueError``/``TypeError`` as ``CommandError``.

    ``what`` (e.g. ``"--env"``, ``"scenario fig9"``) says where the values came from when
    the parameter's name alone would not.
    """
    try:
        return FlockingParams.from_kwargs(**kwargs)
    except (TypeError, ValueError) as e:
        raise CommandError(f"{what}: {e}" if what else str(e)) from None


def distinct(values: Iterable[T], option: str) -> list[T]:
    """``values`` as a list; ``CommandError`` if one is given twice (it would be run twice
    and weigh twice in a mean over seeds)."""
    seen: list[T] = []
    for v in values:
        if v in seen:
            raise CommandError(f"{option}: {v} given twice")
        seen.append(v)
    return seen


def check_video_backend(kind: str) -> None:
    """``CommandError`` if ``--video mp4`` is asked for without imageio-ffmpeg installed."""
    if kind == "mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise CommandError(
            "--video mp4 needs imageio-ffmpeg (pip install 'swarm_env[video]'); or use --video gif"
        )


def check_targets(
    folder: Path, files: Sequence[str], folders: Sequence[str] = (), what: str = "--out"
) -> None:
    """``CommandError`` unless the ``files`` and ``folders`` a command will write inside
    ``folder`` can be written: an existing one must be of its kind (a file where a file
    goes) and a file must open for writing. Matters with ``--overwrite``, which writes into
    a folder as it is."""
    for name in files:
        path = folder / name
        if path.is_dir():
            raise CommandError(f"{what} {folder}: {path} is a folder, where a file goes")
        if path.exists():
            try:
                with path.open("ab"):  # opens for writing, changes nothing
                    pass
            except OSError as e:
                reason = f"{path} is not writable ({e.strerror})"
                raise CommandError(f"{what} {folder}: {reason}") from None
    for name in folders:
        path = folder / name
        if path.exists() and not path.is_dir():
            raise CommandError(f"{what} {folder}: {path} is a file, where a folder goes")
