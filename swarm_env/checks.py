"""Shared checks for every validated config of the project.

``FlockingParams``, ``RewardWeights``, ``Scenario``, the rule controller's
``ControllerChoices`` and the training config all validate their fields with these helpers,
so one rule decides what an integer is, what a number is and how an unknown key is
reported, and every error reads the same way: ``"<name> must be <allowed>, got <value>"``.

- An integer is a Python ``int`` or a NumPy integer scalar, never a ``bool``.
- A number is an integer or a Python/NumPy real float, finite, never a ``bool``; it is
  returned as a Python ``float``.
- Ranges are given as keyword bounds: ``gt``, ``ge``, ``lt``, ``le``.
- An array of real numbers (``real_array``) holds integers and real floats only: the
  values of a NumPy array of integer, unsigned or float dtype, or Python/NumPy ``int`` and
  ``float`` scalars in (nested) lists. ``bool``, complex, string, ``None`` and other
  objects are refused, alone or mixed with numbers (a complex value would lose its
  imaginary part in a conversion, a bool is no coordinate), and so are ints too large for
  a float64.

A failed check raises ``ValueError`` by default; a caller may pass its own subclass
(``error=ConfigError``) so its users can catch one type.
"""

from __future__ import annotations

import difflib
import math
import numbers
import operator
from collections.abc import Callable, Iterable, Sequence
from typing import NoReturn, TypeVar

import numpy as np

T = TypeVar("T")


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


def as_known(
    name: str,
    value: object,
    known: Iterable[str],
    *,
    noun: str = "name",
    error: type[Exception] = ValueError,
) -> str:
    """``value`` if it is a ``str`` in ``known``; else ``error`` naming ``name``: a value that
    is no string is ``"<name> must be a <noun> (a string), got <value>"``, an unknown string
    ``"<name>: unknown <noun> 'x' (did you mean 'y'?); known: [...]"``. For long lists of
    names, where ``as_choice`` would print them all before the value."""
    known = list(known)
    if isinstance(value, str) and value in known:
        return value
    if not isinstance(value, str):
        fail(name, f"{'an' if noun[:1] in 'aeiou' else 'a'} {noun} (a string)", value, error)
    raise error(
        f"{name}: unknown {noun} {value!r}{did_you_mean(value, known)}; known: {sorted(known)}"
    )


def as_str(
    name: str,
    value: object,
    *,
    empty: bool = False,
    one_line: bool = False,
    forbid: str = "",
    error: type[Exception] = ValueError,
) -> str:
    """``value`` as a plain ``str``, or ``error`` naming ``name``: non-empty unless ``empty``,
    without a line break if ``one_line``, and holding none of the characters of ``forbid``."""
    allowed = ("a string" if empty else "a non-empty string") + (" on one line" if one_line else "")
    if forbid:
        allowed += " without " + " or ".join(repr(c) for c in forbid)
    if not isinstance(value, str) or (not value and not empty):
        fail(name, allowed, value, error)
    if (one_line and ("\n" in value or "\r" in value)) or any(c in value for c in forbid):
        fail(name, allowed, value, error)
    return str(value)


def as_list(
    name: str,
    value: object,
    item: Callable[[str, object], T],
    *,
    min_len: int = 1,
    unique: bool = False,
    allowed: str = "",
    error: type[Exception] = ValueError,
) -> list[T]:
    """``value`` (a list or tuple of at least ``min_len`` entries) as the list of
    ``item(f"{name}[{i}]", entry)``, so an entry's error names its place; else ``error``
    naming ``name`` with ``allowed`` (default: "a non-empty list", "a list of N or more
    entries"). With ``unique``, an entry given twice (after ``item``) is refused too."""
    if not allowed:
        allowed = "a list" if min_len <= 0 else "a non-empty list"
        allowed = allowed if min_len <= 1 else f"a list of {min_len} or more entries"
    if not isinstance(value, (list, tuple)) or len(value) < min_len:
        fail(name, allowed, value, error)
    out = [item(f"{name}[{i}]", entry) for i, entry in enumerate(value)]
    for i, entry in enumerate(out):
        if unique and entry in out[:i]:
            raise error(f"{name}: {entry!r} is given twice, got {value!r}")
    return out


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
    arr = real_array(value)
    if arr is None or arr.shape != (2,) or not np.all(np.isfinite(arr)):
        fail(name, "two finite numbers", value, error)
    return (float(arr[0]), float(arr[1]))


# ---- arrays of real numbers ------------------------------------------------------------
REAL_KINDS = frozenset("fiu")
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
    """``value`` as a float64 array if every value in it is a real number (the rule in the
    module docstring), else None. Whole-array work for arrays and lists of arrays."""
    if isinstance(value, np.ndarray):
        kind = value.dtype.kind
        if kind in REAL_KINDS:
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
        if dtypes and {d.kind for d in dtypes} <= REAL_KINDS:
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


def not_real(value: object) -> str:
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
