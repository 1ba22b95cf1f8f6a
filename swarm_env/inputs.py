"""What the flocking world accepts from outside: seeds, start positions and actions.

One rule for both adapters (the PettingZoo ``FlockingEnv`` and the SB3 ``FlockingVecEnv``),
so the same input is accepted or refused the same way through either:

- **Real numbers** are the values of a NumPy array of integer, unsigned or float dtype, or
  Python/NumPy ``int`` and ``float`` scalars in a list or tuple. They are converted to
  float64 (an ``int`` as large as ``10**20`` too; an action is then clipped as usual).
  ``bool``, complex, string, ``None`` and any other object are refused, alone or mixed with
  numbers, and so are NaN, ±inf and integers too large for a float64.
- **An action** is two real numbers (shape ``(2,)``), finite. A failed robot's action is
  ignored, whatever it holds (``as_actions(..., live=)``), through either adapter.
- **Start positions** are an ``(n_robots, 2)`` array of real numbers, finite, at most
  ``FlockingParams.coordinate_limit`` (1e9·d_u) from the origin in each coordinate,
  pairwise distinct and outside every obstacle (the world checks the last, as it holds the
  obstacles).
- **A seed** is ``None`` or an integer >= 0 (Python or NumPy, not ``bool``).
- **Reset options** are ``None`` or a mapping; its one known key is ``"positions"``.
  Unknown keys are not an error but a warning naming them (generic tools, PettingZoo's own
  API test among them, pass options an env may not know), through either adapter.

A refused input raises ``ValueError`` with one line naming it (the robot, for an action),
before anything changes.

The fast path of ``as_actions`` is a few whole-array operations: one stack, a dtype, shape
and finiteness check. Only a refused input (or a list of Python numbers) looks at the
values one by one.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping

import numpy as np

from swarm_env.checks import REAL_KINDS, as_int, did_you_mean, not_real, real_array

RESET_OPTIONS = ("positions",)


def _action_fault(value: object) -> str | None:
    """Why one robot's action is refused, or None if it is a valid action."""
    a = real_array(value)
    if a is None:
        return f"must be real numbers (not bool, complex, str or objects), got {not_real(value)}"
    if a.shape != (2,):
        return f"must have shape (2,), got {a.shape}"
    if not np.isfinite(a).all():
        return f"is not finite: {value!r}"
    return None


def as_actions(
    actions: object,
    n: int,
    label: Callable[[int], str],
    shape: str,
    live: np.ndarray | None = None,
) -> np.ndarray:
    """The actions of ``n`` robots as an ``(n, 2)`` float64 array, or a ``ValueError``.

    ``actions`` is an ``(n, 2)`` array or a list/tuple of ``n`` actions. ``label(i)`` names
    robot ``i`` in a message (``"robot_3"``, ``"sub-env 4 (world 1, robot 1)"``); ``shape``
    says what the whole batch must be (``"(num_envs, 2) = (6, 2)"``).

    ``live`` (an ``(n,)`` bool mask, or None for all) marks the rows that hold a live
    robot's action. The other rows belong to failed robots, whose actions the world
    ignores: whatever they hold (NaN, inf, a string in a list) is neither checked nor
    kept, and their rows of the result are 0. This is the rule of ``FlockingEnv``, which
    ignores an action given for a failed agent, so that both adapters refuse and accept
    the same inputs (docs/environment.md § Action).
    """
    batch = real_array(actions)
    if batch is not None and batch.shape == (n, 2):
        if live is None:
            if np.isfinite(batch).all():
                return batch
        elif np.isfinite(batch[live]).all():
            return np.where(live[:, None], batch, 0.0)
    if live is not None:
        kept = _live_actions(actions, n, live)
        if kept is not None:
            return kept
    raise ValueError(_actions_fault(actions, batch, n, label, shape, live))


def _live_actions(actions: object, n: int, live: np.ndarray) -> np.ndarray | None:
    """A sequence of ``n`` actions whose live ones are valid, as an ``(n, 2)`` array with
    zeros in the other rows; None if it is not that."""
    if isinstance(actions, np.ndarray) and actions.dtype.kind != "O":
        return None  # a numeric array of another shape: refused by shape
    if not isinstance(actions, (list, tuple, np.ndarray)) or len(actions) != n:
        return None
    out = np.zeros((n, 2))
    for i in np.flatnonzero(live).tolist():
        if _action_fault(actions[i]) is not None:
            return None
        out[i] = real_array(actions[i])
    return out


def _actions_fault(
    actions: object,
    batch: np.ndarray | None,
    n: int,
    label: Callable[[int], str],
    shape: str,
    live: np.ndarray | None = None,
) -> str:
    """The message for refused actions: the first (live) robot at fault, or the batch's
    shape."""
    if batch is not None and batch.shape == (n, 2):
        bad = ~np.isfinite(batch).all(axis=1)
        if live is not None:
            bad &= live
        i = int(np.flatnonzero(bad)[0])
        return f"action of {label(i)} is not finite: {batch[i].tolist()}"
    if isinstance(actions, np.ndarray) and actions.dtype.kind != "O":
        if actions.dtype.kind not in REAL_KINDS:
            return f"actions must be real numbers, got dtype {actions.dtype}"
        return f"actions must have shape {shape}, got {actions.shape}"
    if isinstance(actions, (list, tuple)) or (isinstance(actions, np.ndarray) and actions.ndim > 0):
        items = list(actions)
    else:
        return f"actions must be an array of shape {shape}, got {type(actions).__name__}"
    if len(items) != n:
        return f"actions must have shape {shape}, got {len(items)} actions"
    for i, value in enumerate(items):
        if live is not None and not live[i]:
            continue
        fault = _action_fault(value)
        if fault is not None:
            return f"action of {label(i)} {fault}"
    return f"actions must be an array of shape {shape} of real numbers"


def as_positions(positions: object, n: int, limit: float) -> np.ndarray:
    """Explicit start positions as an ``(n, 2)`` float64 array (a copy), or a ``ValueError``:
    real numbers, finite, within ``limit`` of the origin in each coordinate (the world
    passes ``params.coordinate_limit``), distinct. Whether they lie outside the obstacles
    is the world's check."""
    p = real_array(positions)
    if p is None:
        raise ValueError(
            f"positions must be a numeric (N, 2) array of real numbers, got {not_real(positions)}"
        )
    if p.shape != (n, 2):
        raise ValueError(f"positions must have shape ({n}, 2) for n_robots={n}, got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("positions must be finite (found NaN or inf)")
    far = np.abs(p).max(axis=1) > limit
    if far.any():
        i = int(np.flatnonzero(far)[0])
        raise ValueError(
            f"positions must lie within {limit:g} (coordinate_limit, 1e9·d_u) of the origin in "
            f"each coordinate; robot {i} is at {p[i].tolist()}"
        )
    if len(np.unique(p, axis=0)) != n:
        raise ValueError("positions must be distinct (two robots share a position)")
    return p.copy() if p is positions else p


def as_seed(seed: object) -> int | None:
    """``None`` or an int >= 0 (NumPy integers too, never bool), as a Python int."""
    if seed is None:
        return None
    return as_int("seed", seed, ge=0)


def reset_options(options: object, where: str = "reset") -> object | None:
    """The ``"positions"`` of reset options (``None`` if absent), by the rule above: a
    mapping or ``None``, else ``ValueError``; unknown keys are named in a warning (``where``
    says whose options they are)."""
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(
            f"{where}: options must be a dict (known keys: {list(RESET_OPTIONS)}) or None, "
            f"got {type(options).__name__}"
        )
    unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
    if unknown:
        hint = did_you_mean(unknown[0], RESET_OPTIONS)
        warnings.warn(
            f"{where}: ignoring unknown option(s) {unknown}{hint}; known: {list(RESET_OPTIONS)}",
            stacklevel=3,
        )
    return options.get("positions")
