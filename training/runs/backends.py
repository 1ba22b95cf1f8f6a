"""The training backends: the protocol ``swarm-env train`` drives, and one table of them.

A backend is one entry of ``BACKENDS``: its name (``TrainConfig.backend``, ``--backend``)
and where its object lives, as ``"module:attribute"``. The module is imported only when the
backend is used, so a missing extra costs nothing until then, and this table imports none.
Adding a backend is one entry here plus its module (docs/extending.md).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from training.runs.config import TrainConfig

BACKENDS: dict[str, str] = {
    "sb3": "training.sb3.backend:BACKEND",
    "rllib": "training.rllib.backend:BACKEND",
}
"""Each backend's name and the object implementing ``Backend``, imported when used."""


class Backend(Protocol):
    """What ``swarm-env train`` needs of a backend; the run folder, ``status.json``, the
    config and the signals are shared (``training.runs``)."""

    name: str
    """The name in ``BACKENDS`` (``backend = NAME`` in a config, ``--backend NAME``)."""
    article: str
    """How a message names one of its checkpoints: ``"an SB3"``, ``"an RLlib"``."""

    def require(self) -> None:
        """``CommandError`` naming the extra to install if this backend cannot run here."""
        ...

    def is_checkpoint(self, path: Path) -> bool:
        """Whether ``path`` has the shape of one of this backend's checkpoints (a zip file,
        a folder...): how ``--resume PATH`` finds its backend."""
        ...

    def checkpoint_timesteps(self, path: Path) -> int:
        """The robot-steps a checkpoint was saved at; ``CommandError`` naming the file."""
        ...

    def branch_command(self, config: Path, checkpoint: Path) -> str:
        """The command that trains an edited ``config`` as a new run from ``checkpoint``
        (what a refused resume suggests)."""
        ...

    def train(
        self,
        cfg: TrainConfig,
        run_dir: Path,
        resume: Path | None,
        *,
        in_place: bool,
        replace: bool,
        ray_address: str | None,
    ) -> None:
        """Train ``cfg`` in ``run_dir`` (from ``resume`` if given), as ``swarm-env train``."""
        ...


def get_backend(name: str) -> Backend:
    """The backend named ``name`` (a key of ``BACKENDS``; ``ValueError`` otherwise)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; the backends are {', '.join(BACKENDS)}")
    module, _, attribute = BACKENDS[name].partition(":")
    backend: Backend = getattr(importlib.import_module(module), attribute)
    return backend


def backend_of_checkpoint(path: Path) -> Backend:
    """The backend whose checkpoints look like ``path`` (the first in ``BACKENDS`` order).
    A path no backend claims goes to the first backend (SB3), whose reader says what is
    wrong with it (no such file, not a zip ...)."""
    for name in BACKENDS:
        backend = get_backend(name)
        if backend.is_checkpoint(path):
            return backend
    return get_backend(next(iter(BACKENDS)))
