"""Shared checks for every validated config of the project.

``FlockingParams``, ``RewardWeights``, ``Scenario``, the rule controller's
``ControllerChoices`` and the training config all validate their fields with these helpers,
so one rule decides what an integer is, what a number is and how an unknown key is
reported, and every error reads the same way: ``"<name> must be <allowed>, got <value>"``.

- An integer is a Python ``int`` or a NumPy integer scalar, never a ``bool``.
- A number is an integer or a Python/NumPy real float, finite, never a ``bool``; it is
  returned as a Python ``float``.
- Ranges are given as keyword bounds: ``gt``, ``ge``, ``lt``, ``le``.

A failed check raises ``ValueError`` by default; a caller may pass its own subclass
(``error=ConfigError``) so its users can catch one type.
"""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Iterable, Sequence
from typing import NoReturn

import numpy as np


def is_int(value: object) -> bool:
    """True for an ``int`` or a NumPy integer scalar; False for ``bool`` and NumPy bools."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_real(value: object) -> bool:
    """True for an integer (``is_int``) or a real float (Python or NumPy); not bools."""
    if isinstance(value, (bool, np.bool_)):
        return False
    return is_int(value) or isinstance(value, (float, np.floating))


def _bounds_text(gt: float | None, ge: float | None, lt: float | None, le: float | None) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if ge is not None:
        parts.append(f">= {ge:g}")
    if lt is not None:
        parts.append(f"< {lt:g}")
    if le is not None:
        parts.append(f"<= {le:g}")
    return " and ".join(parts)


def _in_bounds(
    v: float, gt: float | None, ge: float | None, lt: float | None, le: float | None
) -> bool:
    return (
        (gt is None or v > gt)
        and (ge is None or v >= ge)
        and (lt is None or v < lt)
        and (le is None or v <= le)
    )


def fail(name: str, allowed: str, value: object, error: type[Exception] = ValueError) -> NoReturn:
    """Raise ``error("<name> must be <allowed>, got <value!r>")``."""
    raise error(f"{name} must be {allowed}, got {value!r}")


def as_int(
    name: str,
    value: object,
    *,
    gt: int | None = None,
    ge: int | None = None,
    lt: int | None = None,
    le: int | None = None,
    error: type[Exception] = ValueError,
    hint: str = "",
) -> int:
    """``value`` as a Python ``int`` within the bounds, or ``error`` naming ``name``;
    ``hint`` is added to the message in parentheses (e.g. what the bounds mean)."""
    bounds = _bounds_text(gt, ge, lt, le)
    allowed = "an int" + (f" {bounds}" if bounds else "") + (f" ({hint})" if hint else "")
    if not is_int(value):
        fail(name, allowed, value, error)
    v = int(value)  # type: ignore[call-overload]  # is_int checked it is an integer
    if not _in_bounds(v, gt, ge, lt, le):
        fail(name, allowed, value, error)
    return v


def as_float(
    name: str,
    value: object,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    error: type[Exception] = ValueError,
    hint: str = "",
) -> float:
    """``value`` as a finite Python ``float`` within the bounds, or ``error`` naming ``name``;
    ``hint`` is added to the message in parentheses (e.g. what the bounds mean)."""
    bounds = _bounds_text(gt, ge, lt, le)
    allowed = "a finite number" + (f" {bounds}" if bounds else "") + (f" ({hint})" if hint else "")
    if not is_real(value):
        fail(name, allowed, value, error)
    assert isinstance(value, numbers.Real)
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range
        fail(name, allowed, value, error)
    if not math.isfinite(v) or not _in_bounds(v, gt, ge, lt, le):
        fail(name, allowed, value, error)
    return v


def as_choice(
    name: str, value: object, choices: Sequence[str], error: type[Exception] = ValueError
) -> str:
    """The entry of ``choices`` equal to ``value`` (a plain ``str`` even for a NumPy string),
    else ``error`` with a suggestion."""
    if isinstance(value, str) and value in choices:
        return choices[list(choices).index(value)]
    hint = did_you_mean(value, choices) if isinstance(value, str) else ""
    raise error(f"{name} must be one of {tuple(choices)}, got {value!r}{hint}")


def did_you_mean(key: str, allowed: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest allowed spelling, or ``""``."""
    close = difflib.get_close_matches(key, list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_known(
    what: str,
    given: Iterable[str],
    allowed: Iterable[str],
    error: type[Exception] = ValueError,
    noun: str = "key",
) -> None:
    """Raise ``error`` naming the first unknown key of ``given``, its closest allowed
    spelling and the allowed keys; ``what`` says whose keys they are, ``noun`` what a key
    is called in the message (``"unknown parameter 'x'"``)."""
    allowed = list(allowed)
    unknown = [k for k in given if k not in allowed]
    if unknown:
        key = unknown[0]
        more = f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""
        raise error(
            f"{what}: unknown {noun} {key!r}{did_you_mean(str(key), allowed)}{more}; "
            f"allowed: {sorted(allowed)}"
        )


def as_pair(name: str, value: object, error: type[Exception] = ValueError) -> tuple[float, float]:
    """``value`` (a sequence or array of two real numbers, NumPy scalars included, no bools)
    as a tuple of two finite Python floats, or ``error`` naming ``name``."""
    allowed = "two finite numbers"
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged input
        fail(name, allowed, value, error)
    if arr.shape != (2,) or arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr)):
        fail(name, allowed, value, error)
    return (float(arr[0]), float(arr[1]))
