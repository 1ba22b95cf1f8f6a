"""A Stable-Baselines3 model as a policy: ``SB3Policy`` (one batched ``predict`` per step)
and ``load_sb3_model`` (the ``model:PATH`` spec's loader, ``training.evaluation.specs``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from baselines.base import BatchPolicy, PolicyError


class SB3Policy(BatchPolicy):
    """A Stable-Baselines3 model acting per robot, with parameter sharing.

    All robots' observations are stacked into one ``(N, obs_dim)`` batch and passed to
    ``model.predict(batch, deterministic=True)``, which returns ``(N, 2)`` actions (already
    clipped to the action space by SB3). ``obs_normalizer`` (e.g. a loaded ``VecNormalize``'s
    ``normalize_obs``), if given, is applied first, for a model trained on normalised input.

    A model whose features extractor reads the neighbour slots as a set
    (``training.sb3.features.NeighborAttentionExtractor``) also runs in an env with fewer slots
    K than it was trained with: the observations are padded with empty slots
    (``training.sb3.features.pad_observations``). Any other difference of shape is refused.
    """

    def __init__(
        self,
        model: Any,
        env: Any,
        name: str = "model",
        obs_normalizer: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        params = env.unwrapped.params
        obs_dim = params.obs_dim
        model_shape = tuple(getattr(model.observation_space, "shape", ()) or ())
        extractor = getattr(getattr(model, "policy", None), "features_extractor", None)
        trained_k = getattr(extractor, "n_neighbors", None)
        self.pad_to: int | None = None
        if (
            model_shape != (obs_dim,)
            and isinstance(trained_k, int)
            and getattr(extractor, "n_lidar_rays", None) == params.n_lidar_rays
            and params.n_neighbors < trained_k
        ):
            from training.sb3.features import pad_observations  # needs torch, as the model does

            self.pad_to = trained_k
            self.n_neighbors, self.n_lidar_rays = params.n_neighbors, params.n_lidar_rays
            self._pad = pad_observations
        elif model_shape != (obs_dim,):
            raise PolicyError(
                f"policy {name!r} expects observations of shape {model_shape}, the env gives "
                f"({obs_dim},): match n_neighbors/n_lidar_rays to the model's training config"
            )
        action_shape = tuple(getattr(model.action_space, "shape", ()) or ())
        if action_shape != (2,):
            raise PolicyError(f"policy {name!r} has action shape {action_shape}, not (2,)")
        self.model = model
        self.obs_normalizer = obs_normalizer

    def act(self, batch: np.ndarray) -> np.ndarray:
        """(N, obs_dim) observations -> (N, 2) actions, one batched ``predict``."""
        if self.pad_to is not None:
            batch = self._pad(batch, self.n_neighbors, self.n_lidar_rays, self.pad_to)
        if self.obs_normalizer is not None:
            batch = self.obs_normalizer(batch)
        actions, _ = self.model.predict(batch, deterministic=True)
        return np.asarray(actions)


def load_sb3_model(spec: str, path: Path, algo_name: str) -> Any:
    """Load the SB3 model zip ``path`` of policy ``spec`` with the SB3 algorithm class
    ``algo_name`` (``PPO`` ...), on the CPU, with torch's threads set for acting. Raises
    ``ValueError`` naming the policy if SB3 is missing, the algorithm is unknown or the file
    cannot be loaded."""
    try:
        import stable_baselines3 as sb3
    except ImportError as e:  # the train extra is optional
        raise ValueError(
            f"policy {spec!r}: stable-baselines3 is not installed (pip install '.[train]')"
        ) from e
    algo = getattr(sb3, algo_name.upper(), None)
    if algo is None:
        raise ValueError(f"policy {spec!r}: unknown SB3 algorithm {algo_name!r} in its config")
    from training.sb3.vec_env import apply_torch_threads  # torch is imported by now

    # One small forward pass per step: torch's default of a thread per core only makes the
    # threads fight over the cores the env steps on; a count the process chose is kept.
    apply_torch_threads("auto")
    try:
        return algo.load(str(path), device="cpu")
    except Exception as e:  # a corrupt or foreign zip: any loader error is a bad argument
        raise ValueError(f"policy {spec!r}: cannot load {str(path)!r}: {e}") from e
