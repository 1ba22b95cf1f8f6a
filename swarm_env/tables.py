"""How a number is written in every table of the project (reports, leaderboard, sweeps).

One formatter, so that a value reads the same on every page: about three significant
digits, no exponent for usual values, ``—`` for an undefined value (NaN) and ``∞`` / ``−∞``
for the infinite ones (a minimum over no pair, a time never reached).
"""

from __future__ import annotations

import math

UNDEFINED = "—"
"""A NaN, or a summary of no value."""


def format_number(x: float) -> str:
    """``x`` in a table cell: ``0``; ``1234``; ``12.35``; ``0.123``; ``1.2e-03``; ``—``; ``∞``."""
    if not math.isfinite(x):
        return UNDEFINED if math.isnan(x) else ("∞" if x > 0 else "−∞")
    if x == 0:
        return "0"
    a = abs(x)
    if a >= 100:
        return f"{x:.0f}"
    if a >= 1:
        return f"{x:.2f}"
    if a >= 0.01:
        return f"{x:.3f}"
    return f"{x:.1e}"


def format_interval(mean: float, low: float, high: float, n: int) -> str:
    """``mean [low, high]`` of ``n`` values; the mean alone when the interval has no width,
    ``—`` when ``n`` is 0."""
    if n == 0:
        return UNDEFINED
    if low == high:
        return format_number(mean)
    return f"{format_number(mean)} [{format_number(low)}, {format_number(high)}]"
