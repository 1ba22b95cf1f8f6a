"""The RLlib backend of ``swarm-env train`` (``training.runs.backends``): RLlib PPO on Ray
(``training.rllib.train``); checkpoints are folders ``checkpoints/rllib_<T>_steps/``."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from training.runs.config import TrainConfig


class RLlibBackend:
    """``backend = "rllib"`` (the ``rllib`` extra)."""

    name = "rllib"
    article = "an RLlib"

    def require(self) -> None:
        """``CommandError`` if ``ray[rllib]`` is not installed."""
        from swarm_env.clitools import CommandError
        from training.rllib.common import RayMissing, require_ray

        try:
            require_ray("--backend rllib")
        except RayMissing as e:
            raise CommandError(str(e)) from None

    def is_checkpoint(self, path: Path) -> bool:
        """An RLlib checkpoint is a folder (``rllib_<T>_steps/``, or ``rllib_model/``)."""
        return path.is_dir()

    def checkpoint_timesteps(self, path: Path) -> int:
        """The timesteps of ``swarm_env.json`` beside RLlib's own files
        (``training.rllib.checkpoints.read_info``)."""
        from swarm_env.clitools import CommandError
        from training.rllib.checkpoints import read_info

        try:
            return int(read_info(path, f"--resume {path}")["timesteps"])
        except ValueError as e:
            raise CommandError(str(e)) from None

    def branch_command(self, config: Path, checkpoint: Path) -> str:
        """A new run of ``config`` (RLlib has no ``init_from``: it starts afresh)."""
        return f"swarm-env train --config {shlex.quote(str(config))}"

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
        """``training.rllib.train.train_rllib``, after saying which PPO settings RLlib
        ignores."""
        from training.rllib.config import ignored_settings
        from training.rllib.train import train_rllib

        ignored = ignored_settings(cfg)
        if ignored:
            print(
                f"swarm-env train: --backend rllib ignores ppo.{', ppo.'.join(ignored)} "
                "(no RLlib equivalent; docs/rllib.md)",
                file=sys.stderr,
            )
        train_rllib(
            cfg, run_dir, resume, in_place=in_place, replace=replace, ray_address=ray_address
        )


BACKEND = RLlibBackend()
