"""Checkpoints to resume from: read and checked before anything is built on them.

``read_checkpoint`` reads a checkpoint's SB3 data without building the model (to plan a
resume); ``load_model`` builds it on the run's env, after checking that its spaces fit.
Every fault is a ``CommandError`` naming the file.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecMonitor

from swarm_env.clitools import CommandError
from training.runs.config import TrainConfig
from training.runs.folder import first_line


def read_checkpoint(path: Path, what: str = "") -> dict[str, Any]:
    """The SB3 data of a PPO checkpoint (spaces, ``num_timesteps``...), without building it.

    Raises ``CommandError`` naming the file (after ``what``, default ``--resume PATH``) if
    it is missing, not a zip (a truncated zip is not one either), a zip that is not an SB3
    model, or a model of another algorithm.
    """
    what = what or f"--resume {path}"
    if not path.is_file():
        raise CommandError(f"{what}: no such checkpoint" + (" (a folder)" if path.is_dir() else ""))
    if not zipfile.is_zipfile(path):
        raise CommandError(f"{what}: not a zip file (truncated or not an SB3 checkpoint)")
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
        if bad is not None:
            raise CommandError(f"{what}: a corrupt zip file ({bad!r} fails its CRC check)")
        data, params, _ = load_from_zip_file(path, device="cpu")
    except CommandError:
        raise
    except Exception as e:  # torch, zipfile and json errors alike mean: not a usable model
        raise CommandError(f"{what}: cannot read it as an SB3 model ({first_line(e)})") from None
    needed = ("policy_class", "observation_space", "action_space", "num_timesteps")
    if data is None or not params or any(k not in data for k in needed):
        raise CommandError(
            f"{what}: a zip file, but not an SB3 model (no model data in it; truncated?)"
        )
    policy = data["policy_class"]
    if not (isinstance(policy, type) and issubclass(policy, ActorCriticPolicy)):
        raise CommandError(f"{what}: not a PPO model (its policy is {policy!r})")
    return data


def _describe(space: Any) -> str:
    shape = getattr(space, "shape", None)
    return f"{type(space).__name__} of shape {shape}" if shape is not None else repr(space)


def _check_spaces(data: dict[str, Any], venv: VecMonitor, what: str, hint: str) -> None:
    for key in ("observation_space", "action_space"):
        theirs, ours = data[key], getattr(venv, key)
        if theirs != ours:
            a, b = _describe(theirs), _describe(ours)
            how = f"{a} vs {b}" if a != b else f"both {a}, other bounds"
            raise CommandError(
                f"{what}: its {key.replace('_', ' ')} differs from the run's env ({how}); "
                f"is it {hint}?"
            )


def init_weights(model: PPO, path: Path, venv: VecMonitor) -> None:
    """Copy the policy weights (actor, critic, log std) of the SB3 model ``path`` into
    ``model`` (``TrainConfig.init_from``); its optimiser and step count stay ``model``'s.
    ``CommandError`` naming the file if it is unreadable, observes or acts otherwise, or
    has another architecture."""
    what = f"init_from {path}"
    _check_spaces(read_checkpoint(path, what), venv, what, "a model of another env")
    _, params, _ = load_from_zip_file(path, device="cpu")
    weights = (params or {}).get("policy")
    if not isinstance(weights, Mapping):
        raise CommandError(f"{what}: an SB3 model without policy weights")
    try:
        model.policy.load_state_dict(weights)
    except (KeyError, RuntimeError) as e:
        raise CommandError(
            f"{what}: its policy's architecture is not this config's (set [attention] and "
            f"[ppo] net_arch as it was trained): {first_line(e)}"
        ) from None


def load_model(path: Path, cfg: TrainConfig, venv: VecMonitor) -> PPO:
    """The PPO of checkpoint ``path`` on ``venv``; ``CommandError`` if it does not fit it."""
    _check_spaces(read_checkpoint(path), venv, f"--resume {path}", "a checkpoint of another run")
    try:
        model = PPO.load(path, env=venv, device="cpu")
    except Exception as e:  # anything SB3 cannot rebuild is an unusable checkpoint
        raise CommandError(f"--resume {path}: cannot load it ({first_line(e)})") from None
    model.verbose = cfg.verbose
    # New episodes, but reproducible from the checkpoint.
    model.set_random_seed(cfg.seed + model.num_timesteps)
    return model
