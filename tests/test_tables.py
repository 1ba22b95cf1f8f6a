"""``swarm_env.tables``: one way to write a number on every page."""

from __future__ import annotations

import math

import pytest

from swarm_env.tables import format_interval, format_number


@pytest.mark.parametrize(
    ("x", "text"),
    [
        (0.0, "0"),
        (-0.0, "0"),
        (1234.4, "1234"),
        (100.0, "100"),
        (12.345, "12.35"),
        (1.0, "1.00"),
        (0.1234, "0.123"),
        (-0.05, "-0.050"),
        (0.00123, "1.2e-03"),
        (math.nan, "—"),
        (math.inf, "∞"),
        (-math.inf, "−∞"),
    ],
)
def test_format_number_known_answers(x: float, text: str) -> None:
    assert format_number(x) == text


def test_format_interval() -> None:
    assert format_interval(2.0, 1.0, 3.0, 3) == "2.00 [1.00, 3.00]"
    assert format_interval(2.0, 2.0, 2.0, 3) == "2.00"  # no width: the mean alone
    assert format_interval(math.nan, math.nan, math.nan, 0) == "—"


def test_the_evaluation_report_and_the_leaderboard_write_a_value_alike() -> None:
    pytest.importorskip("stable_baselines3")
    from training.evaluation import report
    from training.evaluation.harness import MetricSummary
    from training.leaderboard import cell_text

    for v in (
        MetricSummary(100.0, 90.0, 110.0, 3),
        MetricSummary(math.inf, math.inf, math.inf, 3),
        MetricSummary(0.0, -0.5, 0.5, 3),
        MetricSummary(math.nan, math.nan, math.nan, 0),
    ):
        assert report._cell(v) == cell_text(v)
