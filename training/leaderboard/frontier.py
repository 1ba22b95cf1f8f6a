"""The bar a learned method must pass: the frontier that hand-made controls trace.

A leaderboard plan's ``[[frontier]]`` names controllers that are controls: the rules
swept over their own drift (``rules:drift=D``), or with a constant push along G
(``rules+push:C``). It also names a plane of two metrics, by default progress along G
against the fraction of episodes that end as one swarm. Every control is a point in that
plane, its mean over the plan's seeds on the frontier's scenario. A judged controller
counts as better only if it lies beyond the controls' frontier: no control is at least as
good on both metrics (``dominated_by``). So at equal cohesion it must go further, and at
equal speed it must be more cohesive. The page shows the plot and a table, each point
with its interval, and the verdicts are of the means.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.registry import EpisodeMetric, finite_mean
from swarm_env.tables import format_interval, format_number
from training.evaluation.harness import MetricSummary, bootstrap_ci
from training.leaderboard.plan import Controller, Frontier, Plan


def _controller(plan: Plan, name: str) -> Controller:
    return next(c for c in plan.controllers if c.name == name)


def _oriented(value: float, metric: EpisodeMetric) -> float:
    """``value`` with higher better (a lower-is-better metric negated)."""
    return -value if metric.better == "lower" else value


def dominated_by(
    point: Mapping[str, MetricSummary],
    controls: Mapping[str, Mapping[str, MetricSummary]],
    x: EpisodeMetric,
    y: EpisodeMetric,
) -> list[str]:
    """The controls at least as good as ``point`` on both ``x`` and ``y`` (their means, in
    each metric's better direction); [] if ``point`` lies beyond the frontier."""
    px, py = _oriented(point[x.key].mean, x), _oriented(point[y.key].mean, y)
    return [
        name
        for name, c in controls.items()
        if _oriented(c[x.key].mean, x) >= px and _oriented(c[y.key].mean, y) >= py
    ]


def frontier_scores(
    plan: Plan, frontier: Frontier, episodes: Mapping[str, Any]
) -> dict[str, dict[str, MetricSummary] | None]:
    """Every control's and judged controller's scores on the frontier's scenario (``None``
    for a controller whose episodes are not all on file yet)."""
    from training.leaderboard.page import score  # page imports this module: here, not above

    metrics = [frontier.x, frontier.y, *frontier.also]
    return {
        name: score(
            plan,
            _controller(plan, name),
            frontier.scenario,
            plan.env,
            plan.seeds,
            episodes,
            metrics,
        )
        for name in (*frontier.controls, *frontier.judged)
    }


def seed_values(
    plan: Plan, name: str, scenario: str, metric: EpisodeMetric, episodes: Mapping[str, Any]
) -> np.ndarray | None:
    """Per evaluation seed (the plan's, in order), the controller's value of ``metric``: a
    method's is the mean over its training seeds. None until every episode is on file."""
    from training.leaderboard.page import cell_rows, row_values  # page imports this module

    rows = cell_rows(plan, _controller(plan, name), scenario, plan.env, plan.seeds, episodes)
    if rows is None:
        return None
    per_spec = [row_values(r, metric.key) for r in rows.values()]
    return np.array([finite_mean(seed) for seed in zip(*per_spec)])  # NaN: no value


def paired_difference(
    plan: Plan, name: str, baseline: str, frontier: Frontier, episodes: Mapping[str, Any]
) -> tuple[MetricSummary, float] | None:
    """``name`` minus ``baseline`` on the frontier's ``x``, seed by seed (both ran the same
    evaluation seeds): the mean difference with its percentile-bootstrap interval, and the
    two-sided Wilcoxon signed-rank p-value (``scipy.stats.wilcoxon``; 1.0 when every
    difference is 0), over the seeds where both have a value. None until both are on
    file."""
    from scipy.stats import wilcoxon

    ours = seed_values(plan, name, frontier.scenario, frontier.x, episodes)
    theirs = seed_values(plan, baseline, frontier.scenario, frontier.x, episodes)
    if ours is None or theirs is None:
        return None
    diff = ours - theirs
    diff = diff[np.isfinite(diff)]  # a seed where either has no value is left out
    if diff.size == 0:
        return bootstrap_ci(diff, seed=0), float("nan")
    p = 1.0 if not np.any(diff) else float(wilcoxon(diff).pvalue)
    return bootstrap_ci(diff, seed=0), p


def frontier_table(plan: Plan, frontier: Frontier, episodes: Mapping[str, Any]) -> list[str]:
    """The markdown lines of the frontier's table: each controller's point, its paired
    difference from the baseline on ``x`` (when the frontier names one), and the verdict
    on each judged one."""
    scores = frontier_scores(plan, frontier, episodes)
    controls = {n: s for n in frontier.controls if (s := scores[n]) is not None}
    metrics = [frontier.x, frontier.y, *frontier.also]
    header = ["controller", "role", *(m.label + _arrow(m) for m in metrics)]
    if frontier.baseline:
        header.append(f"{frontier.x.label} minus `{frontier.baseline}`'s, paired (Wilcoxon p)")
    header.append("verdict")
    lines = [
        "| " + " | ".join(header) + " |",
        "|---|---" + "|---:" * (len(header) - 3) + "|---|",
    ]
    for name in (*frontier.controls, *frontier.judged):
        s = scores[name]
        c = _controller(plan, name)
        role = "control" if name in frontier.controls else "judged"
        if s is None:
            cells = ["not run yet"] * len(metrics)
            verdict = ""
        else:
            cells = [_cell(s[m.key]) for m in metrics]
            verdict = "" if role == "control" else _verdict(s, controls, frontier)
        if frontier.baseline:
            cells.append(_paired_text(plan, name, frontier, episodes))
        lines.append("| " + " | ".join([c.label, role, *cells, verdict]) + " |")
    return lines


def _paired_text(plan: Plan, name: str, frontier: Frontier, episodes: Mapping[str, Any]) -> str:
    assert frontier.baseline is not None
    if name == frontier.baseline:
        return "(the baseline)"
    paired = paired_difference(plan, name, frontier.baseline, frontier, episodes)
    if paired is None:
        return "not run yet"
    diff, p = paired
    return f"{_cell(diff)} (p = {p:.2g})"


LATTICE_KEY = "final_distance_matrix_error"
LATTICE_FACTOR, LATTICE_FLOOR = 2.0, 0.05
"""The lattice bar of issue 25's goal: a final DM error at most max(2 x the baseline's,
0.05). A point beyond the frontier without a lattice is said to be so, not counted."""


def _verdict(
    point: Mapping[str, MetricSummary],
    controls: Mapping[str, Mapping[str, MetricSummary]],
    frontier: Frontier,
) -> str:
    if len(controls) < len(frontier.controls):
        return "not judged yet (controls not all run)"
    beaten = dominated_by(point, controls, frontier.x, frontier.y)
    if beaten:
        return "within: " + ", ".join(f"`{n}`" for n in beaten) + " at least as good on both"
    notes = []
    x = frontier.x
    if all(
        _oriented(point[x.key].mean, x) > _oriented(c[x.key].mean, x) for c in controls.values()
    ):
        notes.append(f"past every control on {x.label}, where the frontier is not measured")
    base = controls.get(frontier.baseline or "")
    if base is not None and LATTICE_KEY in point and LATTICE_KEY in base:
        bar = max(LATTICE_FACTOR * base[LATTICE_KEY].mean, LATTICE_FLOOR)
        if not point[LATTICE_KEY].mean <= bar:
            dm = format_number(point[LATTICE_KEY].mean)
            return (
                f"beyond in this plane, but no lattice: DM error {dm} > {format_number(bar)}"
                + "".join(f"; {n}" for n in notes)
            )
    return "**beyond the frontier**" + "".join(f" ({n})" for n in notes)


def _cell(v: MetricSummary) -> str:
    return format_interval(v.mean, v.low, v.high, v.n)


def _arrow(m: EpisodeMetric) -> str:
    return f" {m.arrow}" if m.arrow else ""


def plot_frontier(plan: Plan, frontier: Frontier, episodes: Mapping[str, Any], path: Path) -> Path:
    """The plane of ``x`` and ``y``: the controls as points with their intervals, the
    frontier as the staircase through the ones no control dominates, and every judged
    controller as a marker with its intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores = frontier_scores(plan, frontier, episodes)
    x, y = frontier.x, frontier.y
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    controls = [(n, s) for n in frontier.controls if (s := scores[n]) is not None]
    # The frontier: the boundary of what the controls reach, a staircase through the controls
    # no other control is at least as good as on both (their region lies below and left).
    efficient = [
        (n, s)
        for n, s in controls
        if dominated_by(s, {m: t for m, t in controls if m != n}, x, y) == []
    ]
    efficient.sort(key=lambda ns: _oriented(ns[1][x.key].mean, x))
    if efficient:
        xs = [s[x.key].mean for _, s in efficient]
        ys = [s[y.key].mean for _, s in efficient]
        shown = [t for t in scores.values() if t is not None]
        # Closed at both ends: level to the left of the first, down after the last.
        xs = [min(t[x.key].mean for t in shown), *xs, xs[-1]]
        ys = [ys[0], *ys, min(t[y.key].mean for t in shown)]
        ax.step(
            xs,
            ys,
            where="pre",
            color="0.6",
            zorder=1,
            label="the frontier of the controls",
        )
    for name, s in controls:
        _point(ax, s, x, y, color="0.35", marker="o", label=None)
        ax.annotate(
            _controller(plan, name).label,
            (s[x.key].mean, s[y.key].mean),
            fontsize=7,
            color="0.3",
            xytext=(4, -9),
            textcoords="offset points",
        )
    cmap = plt.get_cmap("tab10")
    for k, name in enumerate(frontier.judged):
        s = scores[name]
        if s is not None:
            label = _controller(plan, name).label
            _point(ax, s, x, y, color=cmap(k % 10), marker="D", label=label)
    ax.set_xlabel(x.label + _arrow(x))
    ax.set_ylabel(y.label + _arrow(y))
    ax.set_title(
        f"{frontier.label}: {plan.env.get('n_robots', '')} robots, {len(plan.seeds)} seeds "
        "(grey: the hand-made controls)",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _point(
    ax: Any,
    s: Mapping[str, MetricSummary],
    x: EpisodeMetric,
    y: EpisodeMetric,
    *,
    color: Any,
    marker: str,
    label: str | None,
) -> None:
    sx, sy = s[x.key], s[y.key]
    ax.errorbar(
        [sx.mean],
        [sy.mean],
        xerr=[[sx.mean - sx.low], [sx.high - sx.mean]],
        yerr=[[sy.mean - sy.low], [sy.high - sy.mean]],
        fmt=marker,
        color=color,
        ms=5,
        capsize=2,
        lw=0.8,
        label=label,
        zorder=2,
    )


def frontier_section(
    plan: Plan, episodes: Mapping[str, Any], plots: Sequence[Path], rel: Any
) -> list[str]:
    """The page's lines for every frontier: the rule, the plot and the table."""
    if not plan.frontiers:
        return []
    lines = [
        "",
        "## The frontier of the hand-made controls",
        "",
        "A judged controller counts as better only if no control is at least as good on both "
        "axes (their means over the seeds): further at equal cohesion, or more cohesive at "
        "equal speed (`training.leaderboard.frontier.dominated_by`). Intervals as in the "
        "tables above.",
    ]
    for frontier, plot in zip(plan.frontiers, plots, strict=True):
        lines += [
            "",
            f"### {frontier.label}",
            "",
            f"![{frontier.label}]({rel(plan.page, plot)})",
            "",
            *frontier_table(plan, frontier, episodes),
        ]
    return lines
