"""RLlib checkpoints: where they go, what is saved beside them, and reading them back."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ray.rllib.algorithms.algorithm import Algorithm


from training.rllib.common import CHECKPOINT_FILE, INFO_FILE


# ---- checkpoints ----------------------------------------------------------------------------
def checkpoint_dir(run_dir: Path, timesteps: int) -> Path:
    """``run_dir/checkpoints/rllib_<T>_steps`` (a folder: RLlib checkpoints are folders)."""
    from training.runs.folder import CHECKPOINTS

    return run_dir / CHECKPOINTS / f"rllib_{timesteps}_steps"


def is_checkpoint(path: Path) -> bool:
    """True if ``path`` is a folder holding an RLlib Algorithm checkpoint."""
    return path.is_dir() and (path / CHECKPOINT_FILE).is_file()


def read_info(path: Path, what: str) -> dict[str, Any]:
    """The ``swarm_env.json`` of a checkpoint written by ``train_rllib``: ``timesteps``,
    ``n_robots``, ``policies``, ``modules``, ``obs_dim``. ``ValueError`` naming ``what`` if
    ``path`` is no such checkpoint."""
    if not path.exists():
        raise ValueError(f"{what}: no such checkpoint folder")
    if not is_checkpoint(path):
        raise ValueError(
            f"{what}: not an RLlib checkpoint (a folder with {CHECKPOINT_FILE}, as "
            "algo.save() writes)"
        )
    try:
        info = json.loads((path / INFO_FILE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(
            f"{what}: an RLlib checkpoint, but not one of swarm-env train (no {INFO_FILE})"
        ) from None
    except (OSError, ValueError) as e:
        raise ValueError(f"{what}: its {INFO_FILE} cannot be read: {e}") from None
    keys = ("timesteps", "n_robots", "policies", "modules", "obs_dim")
    if not isinstance(info, dict) or any(k not in info for k in keys):
        raise ValueError(f"{what}: its {INFO_FILE} lacks one of {list(keys)}")
    return info


def save_checkpoint(algo: Algorithm, path: Path, info: Mapping[str, Any]) -> Path:
    """``algo.save_to_path`` into ``path`` (written beside it, then renamed into place, so a
    kill leaves no half checkpoint under the final name) with ``INFO_FILE``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    (tmp / INFO_FILE).write_text(json.dumps(dict(info), indent=2) + "\n", encoding="utf-8")
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path
