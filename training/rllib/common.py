"""What the RLlib modules share: names, files, and the check that the ``rllib`` extra is there."""

from __future__ import annotations

import importlib.util
from typing import TYPE_CHECKING

from training.runs.folder import RUN_FILES

if TYPE_CHECKING:
    pass


ENV_NAME = "swarm_env_flocking_v0"
"""The name ``rllib_config`` registers the env under (``ray.tune.registry.register_env``)."""
SHARED = "shared"
"""The module id of the shared policy."""
POLICY_MODES = ("shared", "independent")
CHECKPOINT_FILE = "rllib_checkpoint.json"  # RLlib's own marker of an Algorithm checkpoint
INFO_FILE = "swarm_env.json"  # ours, beside it: timesteps, robots, policies
MODEL_DIR = "rllib_model"  # the final checkpoint of a finished run, in the run folder
PROGRESS_FILE = "progress.jsonl"  # one line of metrics per PPO iteration
assert {MODEL_DIR, PROGRESS_FILE} <= set(RUN_FILES), "--overwrite must remove them"
EXTRA_HINT = "pip install 'swarm-env[rllib]'"
CPUS_PER_ENV_RUNNER = 1
"""The CPUs of Ray each remote env runner reserves (``num_cpus_per_env_runner``)."""


class RayMissing(ImportError):
    """``ray[rllib]`` is not installed; the message says how to install it."""


def require_ray(what: str) -> None:
    """Raise ``RayMissing`` naming ``what`` if ``ray.rllib`` cannot be imported."""
    try:
        found = importlib.util.find_spec("ray") is not None
        found = found and importlib.util.find_spec("ray.rllib") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise RayMissing(f"{what} needs ray[rllib], which is not installed ({EXTRA_HINT})")
