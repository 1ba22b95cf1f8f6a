"""RLlib (Ray, new API stack) on the flocking env: PPO config, training run, policy, sampling rate.

The env reaches RLlib through its stock PettingZoo adapter, ``ParallelPettingZooEnv``,
registered under ``ENV_NAME``. PPO trains either one shared RLModule for every robot
(parameter sharing, the default: ``policy_mapping_fn`` maps each robot to ``"shared"``) or
one module per robot (``policies="independent"``).

- ``rllib_config(**env_kwargs) -> PPOConfig``: the Python entry point.
- ``train_rllib``: ``swarm-env train --backend rllib``, in the run folder of the SB3 backend
  (``training.runs.folder``): ``config.toml``, ``status.json``, ``checkpoints/`` and the
  same signal and resume rules (``training.commands.train``).
- ``RLlibPolicy`` / ``rllib_policy``: a checkpoint acting in ``swarm-env evaluate`` / ``run``
  (the ``rllib:PATH`` policy spec, ``training.evaluation.specs``).
- ``sampling_rate``: the env runners' sampling throughput (``swarm-env bench``).

Timesteps (``total_timesteps``, ``checkpoint_every``, ``status.json``) are robot-steps, as
in the SB3 backend: one per robot per env step, i.e. env steps times ``n_robots`` (every
robot steps every env step; the agent set never changes).

Ray, torch and RLlib are imported inside the functions that need them: importing this
package costs nothing, and a missing extra is a one-line error (``require_ray``).

The modules: ``common`` (names, files, ``require_ray``), ``config`` (the env and the PPO
config), ``session`` (Ray sessions), ``checkpoints``, ``train`` (the run), ``policy`` (a
checkpoint acting) and ``sampling`` (throughput). This package re-exports their public names.
"""

from training.rllib.checkpoints import checkpoint_dir, is_checkpoint, read_info, save_checkpoint
from training.rllib.common import (
    CHECKPOINT_FILE,
    CPUS_PER_ENV_RUNNER,
    ENV_NAME,
    EXTRA_HINT,
    INFO_FILE,
    MODEL_DIR,
    POLICY_MODES,
    PROGRESS_FILE,
    SHARED,
    RayMissing,
    require_ray,
)
from training.rllib.config import (
    PPO_IGNORED,
    PPO_KEYS,
    check_policies,
    config_of,
    ignored_settings,
    make_env,
    map_to_own,
    map_to_shared,
    module_ids,
    register,
    rllib_config,
)
from training.rllib.policy import RLlibPolicy, load_modules, module_dir, resolve_checkpoint
from training.rllib.sampling import sampling_rate
from training.rllib.session import check_runner_cpus, check_runners, ray_cpus, start_ray
from training.rllib.train import build_algo, env_steps_of, progress_row, train_rllib, trim_progress

__all__ = [
    "CHECKPOINT_FILE",
    "CPUS_PER_ENV_RUNNER",
    "ENV_NAME",
    "EXTRA_HINT",
    "INFO_FILE",
    "MODEL_DIR",
    "POLICY_MODES",
    "PPO_IGNORED",
    "PPO_KEYS",
    "PROGRESS_FILE",
    "SHARED",
    "RLlibPolicy",
    "RayMissing",
    "build_algo",
    "check_policies",
    "check_runner_cpus",
    "check_runners",
    "checkpoint_dir",
    "config_of",
    "env_steps_of",
    "ignored_settings",
    "is_checkpoint",
    "load_modules",
    "make_env",
    "map_to_own",
    "map_to_shared",
    "module_dir",
    "module_ids",
    "progress_row",
    "ray_cpus",
    "read_info",
    "register",
    "require_ray",
    "resolve_checkpoint",
    "rllib_config",
    "sampling_rate",
    "save_checkpoint",
    "start_ray",
    "train_rllib",
    "trim_progress",
]
