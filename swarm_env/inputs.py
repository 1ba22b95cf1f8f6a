"""What the flocking world accepts from outside: seeds, start positions and actions.

One rule for both adapters (the PettingZoo ``FlockingEnv`` and the SB3 ``FlockingVecEnv``),
so the same input is accepted or refused the same way through either:

- **Real numbers** are the values of a NumPy array of integer, unsigned or float dtype, or
  Python/NumPy ``int`` and ``float`` scalars in a list or tuple. They are converted to
  float64 (an ``int`` as large as ``10**20`` too; an action is then clipped as usual).
  ``bool``, complex, string, ``None`` and any other object are refused, alone or mixed with
  numbers, and so are NaN, ±inf and integers too large for a float64.
- **An action** is two real numbers (shape ``(2,)``), finite.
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

import operator
import warnings
from collections.abc import Callable, Mapping

import numpy as np

from swarm_env.checks import as_int, did_you_mean

RESET_OPTIONS = ("positions",)

_REAL_KINDS = frozenset("fiu")
_dtype_of = operator.attrgetter("dtype")


def _is_real_type(t: type) -> bool:
    """Python/NumPy int or float types, never bool (a subclass of int)."""
    return issubclass(t, (int, float, np.integer, np.floating)) and not issubclass(
        t, (bool, np.bool_)
    )


def _real_objects(obj: np.ndarray) -> np.ndarray | None:
    """An object array's values as float64, or None if any value is not a real number."""
    if not all(map(_is_real_type, set(map(type, obj.flat)))):
        return None
    try:
        return obj.astype(np.float64)
    except OverflowError:  # an int beyond float64's range
        return None


def real_array(value: object) -> np.ndarray | None:
    """``value`` as a float64 array if every value in it is a real number (see the module
    docstring), else None. Whole-array work for arrays and lists of arrays."""
    if isinstance(value, np.ndarray):
        kind = value.dtype.kind
        if kind in _REAL_KINDS:
            return value.astype(np.float64, copy=False)
        if kind != "O":
            return None
        return _real_objects(value)
    if isinstance(value, (list, tuple)):
        try:
            # A list of arrays (one action per agent, say): if their dtypes are real, one
            # conversion does; else (or for lists of numbers) the values are looked at below.
            dtypes = set(map(_dtype_of, value))
        except AttributeError:  # an item that is no array
            dtypes = {np.dtype(object)}
        if dtypes and {d.kind for d in dtypes} <= _REAL_KINDS:
            try:
                return np.asarray(value, dtype=np.float64)
            except ValueError:  # ragged
                return None
    elif not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    try:
        obj = np.array(value, dtype=object)
    except ValueError:  # ragged
        return None
    return _real_objects(obj)


def _not_real(value: object) -> str:
    """Why ``value`` is not an array of real numbers (for an error message)."""
    if isinstance(value, np.ndarray) and value.dtype.kind != "O":
        return f"dtype {value.dtype}"
    try:
        obj = np.array(value, dtype=object)
    except ValueError:
        return "a ragged nesting"
    bad = sorted({type(x).__name__ for x in obj.flat if not _is_real_type(type(x))})
    if bad:
        return ", ".join(bad)
    return "an int too large for float64"


def _action_fault(value: object) -> str | None:
    """Why one robot's action is refused, or None if it is a valid action."""
    a = real_array(value)
    if a is None:
        return f"must be real numbers (not bool, complex, str or objects), got {_not_real(value)}"
    if a.shape != (2,):
        return f"must have shape (2,), got {a.shape}"
    if not np.isfinite(a).all():
        return f"is not finite: {value!r}"
    return None


def as_actions(actions: object, n: int, label: Callable[[int], str], shape: str) -> np.ndarray:
    """The actions of ``n`` robots as an ``(n, 2)`` float64 array, or a ``ValueError``.

    ``actions`` is an ``(n, 2)`` array or a list/tuple of ``n`` actions. ``label(i)`` names
    robot ``i`` in a message (``"robot_3"``, ``"sub-env 4 (world 1, robot 1)"``); ``shape``
    says what the whole batch must be (``"(num_envs, 2) = (6, 2)"``).
    """
    batch = real_array(actions)
    if batch is not None and batch.shape == (n, 2) and np.isfinite(batch).all():
        return batch
    raise ValueError(_actions_fault(actions, batch, n, label, shape))


def _actions_fault(
    actions: object, batch: np.ndarray | None, n: int, label: Callable[[int], str], shape: str
) -> str:
    """The message for refused actions: the first robot at fault, or the batch's shape."""
    if batch is not None and batch.shape == (n, 2):
        i = int(np.flatnonzero(~np.isfinite(batch).all(axis=1))[0])
        return f"action of {label(i)} is not finite: {batch[i].tolist()}"
    if isinstance(actions, np.ndarray) and actions.dtype.kind != "O":
        if actions.dtype.kind not in _REAL_KINDS:
            return f"actions must be real numbers, got dtype {actions.dtype}"
        return f"actions must have shape {shape}, got {actions.shape}"
    if isinstance(actions, (list, tuple)) or (isinstance(actions, np.ndarray) and actions.ndim > 0):
        items = list(actions)
    else:
        return f"actions must be an array of shape {shape}, got {type(actions).__name__}"
    if len(items) != n:
        return f"actions must have shape {shape}, got {len(items)} actions"
    for i, value in enumerate(items):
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
            f"positions must be a numeric (N, 2) array of real numbers, got {_not_real(positions)}"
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
