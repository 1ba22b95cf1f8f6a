"""The SB3 backend of ``swarm-env train`` (``training.runs.backends``): PPO with parameter
sharing on ``FlockingVecEnv`` (``training.sb3.trainer``); checkpoints are zip files."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from training.runs.config import TrainConfig


class SB3Backend:
    """``backend = "sb3"``, the default."""

    name = "sb3"
    article = "an SB3"

    def require(self) -> None:
        """Nothing to check: ``swarm-env train`` needs the ``train`` extra to start at all."""

    def is_checkpoint(self, path: Path) -> bool:
        """An SB3 checkpoint is a zip file (``model_<T>_steps.zip``); a path no backend
        claims comes here too (``backend_of_checkpoint``), and ``read_checkpoint`` says
        what is wrong with it."""
        return path.suffix == ".zip" and not path.is_dir()

    def checkpoint_timesteps(self, path: Path) -> int:
        """``num_timesteps`` of the zip's data, read without building the model."""
        from training.sb3.checkpoints import read_checkpoint

        return int(read_checkpoint(path)["num_timesteps"])

    def branch_command(self, config: Path, checkpoint: Path) -> str:
        """A new run of ``config`` whose weights start from ``checkpoint`` (``init_from``)."""
        return f"swarm-env train --config {shlex.quote(str(config))} --set " + shlex.quote(
            f"init_from={checkpoint}"
        )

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
        """``training.sb3.trainer.train`` (``ray_address`` is RLlib's; the config refuses
        RLlib settings with this backend)."""
        from training.sb3.trainer import train

        train(cfg, run_dir, resume, in_place=in_place, replace=replace)


BACKEND = SB3Backend()
