"""One base for every policy: a PettingZoo observation dict in, an action dict out.

A policy of this project acts on all robots at once: ``act`` maps an ``(N, obs_dim)``
batch of observations to ``(N, 2)`` actions. ``BatchPolicy`` owns what every policy needs
around that, once:

- ``__call__``: the PettingZoo form, ``{agent: observation} -> {agent: action}`` with the
  same keys in the same order, through one ``act`` call (``observation_batch`` builds the
  batch and says which agent's observation has the wrong shape);
- ``cap_norm``: the norm cap of an action at 1, which keeps its direction (the world would
  otherwise clip each component on its own);
- ``seed``: the evaluation harness calls ``policy.seed(episode_seed)`` before each episode;
  a policy without randomness has nothing to seed.

The rule controller, the comparators, the simple policies and the learned ones (SB3,
RLlib, residual) all derive from it, so a new policy writes ``act`` and nothing else.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def observation_batch(observations: Mapping[str, Any]) -> tuple[list[str], np.ndarray]:
    """The agents of ``observations`` and their observations as one ``(N, obs_dim)`` array.

    ``ValueError`` names the first agent whose observation is not a 1-D array of the first
    one's length. The array keeps the observations' dtype (``act`` checks and converts it).
    """
    keys = list(observations)
    if not keys:
        return keys, np.zeros((0, 0), dtype=np.float32)
    # One np.array call builds the batch (np.stack of N small arrays costs several times
    # more).
    values = list(observations.values())
    error: ValueError | None = None
    try:
        batch = np.array(values)
    except ValueError as err:  # ragged shapes
        error, batch = err, np.empty(0)
    if batch.ndim != 2:
        shapes = {k: np.shape(v) for k, v in zip(keys, values)}
        odd = next((k for k in keys if shapes[k] != shapes[keys[0]]), None)
        if odd is None and len(shapes[keys[0]]) == 1 and error is not None:
            raise error  # the shapes are fine: numpy's own message says what is wrong
        seen = f"{keys[0]} has shape {shapes[keys[0]]}"
        if odd is not None:
            seen += f", {odd} has shape {shapes[odd]}"
        raise ValueError(
            f"observations must be one 1-D array per agent, all of the same length; {seen}"
        ) from error
    return keys, batch


def cap_norm(action: ArrayLike) -> NDArray[np.float32]:
    """``(N, 2)`` actions scaled to norm at most 1, direction kept, as float32."""
    action = np.asarray(action, dtype=np.float64)
    norm = np.hypot(action[:, 0], action[:, 1])
    return (action / np.maximum(norm, 1.0)[:, None]).astype(np.float32)


def cap_sum(base: ArrayLike, extra: np.ndarray) -> NDArray[np.float32]:
    """``base + extra`` per row, scaled to norm at most 1 with its direction kept, float32:
    (N, 2) -> (N, 2). A norm within 1e-6 of 1 is left to the world's own cap, so that a zero
    ``extra`` passes a float32 ``base`` through bit for bit. The sum of a policy's action and
    a correction: the residual policies' (``training.sb3.residual.compose``) and the rules'
    constant push (``baselines.push``)."""
    action = np.asarray(base, np.float64) + extra
    norm = np.hypot(action[:, 0], action[:, 1])
    divisor = np.where(norm > 1.0 + 1e-6, norm, 1.0)
    return (action / divisor[:, None]).astype(np.float32)


class BatchPolicy:
    """Base of every policy: subclasses write ``act``; see the module docstring."""

    def act(self, batch: np.ndarray) -> np.ndarray:
        """``(N, obs_dim)`` observations -> ``(N, 2)`` actions."""
        raise NotImplementedError

    def seed(self, seed: int) -> None:
        """Restart the policy's randomness for an episode seeded ``seed``; a policy without
        randomness has nothing to restart."""

    def no_agents(self) -> None:
        """Called instead of ``act`` when the observation dict is empty (every robot has
        failed): a policy that reports per-robot state resets it here."""

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        """PettingZoo observation dict -> action dict with the same keys, in their order."""
        keys, batch = observation_batch(observations)
        if not keys:
            self.no_agents()
            return {}
        return dict(zip(keys, self.act(batch)))


class PolicyError(ValueError):
    """A policy broke the API (raised, or returned actions the env rejects); names it."""
