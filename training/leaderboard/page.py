"""The leaderboard's page: per-scenario tables, robustness curves, claims judged, and the
markdown page, built from the episodes file alone."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.registry import EPISODE_METRICS, EpisodeMetric, finite_mean
from swarm_env.tables import format_interval, format_number
from training.evaluation.harness import (
    MetricSummary,
    bootstrap_ci,
    iqm_ci,
)
from training.leaderboard.episodes import episode_key
from training.leaderboard.frontier import frontier_section
from training.leaderboard.plan import (
    CLAIM_METRICS,
    EPISODES_FILE,
    Axis,
    Claim,
    Controller,
    Plan,
)


# ---- the scores ----------------------------------------------------------------------------
def cell_rows(
    plan: Plan,
    controller: Controller,
    scenario: str,
    env: Mapping[str, Any],
    seeds: Sequence[int],
    episodes: Mapping[str, Mapping[str, Any]],
) -> dict[str, list[Mapping[str, Any]]] | None:
    """Per spec of the controller, its rows on one cell in seed order; ``None`` until every
    episode of the cell is on file."""
    rows: dict[str, list[Mapping[str, Any]]] = {}
    for spec in controller.specs:
        keys = [episode_key(spec, scenario, env, s, plan.record_every) for s in seeds]
        if any(k not in episodes for k in keys):
            return None
        rows[spec] = [episodes[k] for k in keys]
    return rows


def row_values(rows: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    """The metric ``key`` of each row, NaN where the row holds null (no value)."""
    return [math.nan if r["metrics"][key] is None else float(r["metrics"][key]) for r in rows]


def score(
    plan: Plan,
    controller: Controller,
    scenario: str,
    env: Mapping[str, Any],
    seeds: Sequence[int],
    episodes: Mapping[str, Mapping[str, Any]],
    metrics: Sequence[EpisodeMetric],
) -> dict[str, MetricSummary] | None:
    """The controller's score on one cell, per metric: mean [bootstrap CI] over the seeds of
    one policy, or the IQM [stratified bootstrap CI] across a method's training seeds of each
    seed's mean; ``None`` until every episode of the cell is on file."""
    rows = cell_rows(plan, controller, scenario, env, seeds, episodes)
    if rows is None:
        return None

    def values(spec: str, key: str) -> list[float]:
        return row_values(rows[spec], key)

    if not controller.is_method:
        return {m.key: bootstrap_ci(values(controller.specs[0], m.key), seed=0) for m in metrics}
    scores = [[finite_mean(values(spec, m.key)) for m in metrics] for spec in controller.specs]
    return dict(zip((m.key for m in metrics), iqm_ci(scores, seed=0), strict=True))


def cell_text(v: MetricSummary) -> str:
    """``mean [low, high]``, or the mean alone when the interval has no width
    (``swarm_env.tables.format_interval``)."""
    return format_interval(v.mean, v.low, v.high, v.n)


def _arrow(m: EpisodeMetric) -> str:
    return {"higher": " ↑", "lower": " ↓"}.get(m.better, "")


def best_rows(values: Sequence[MetricSummary], m: EpisodeMetric) -> set[int]:
    """The rows holding the best mean of a column (all ties), none if neither is better."""
    finite = [(i, v.mean) for i, v in enumerate(values) if math.isfinite(v.mean)]
    if not m.better or not finite:
        return set()
    pick = max if m.better == "higher" else min
    best = pick(x for _, x in finite)
    return {i for i, x in finite if x == best}


def scenario_table(plan: Plan, scenario: str, episodes: Mapping[str, Any]) -> str:
    """The markdown table of every controller on one scenario; the best mean of each
    column in bold."""
    scores = [
        score(plan, c, scenario, plan.env, plan.seeds, episodes, plan.metrics)
        for c in plan.controllers
    ]
    header = ["controller", *(m.label + _arrow(m) for m in plan.metrics)]
    lines = ["| " + " | ".join(header) + " |", "|---" + "|---:" * len(plan.metrics) + "|"]
    missing = MetricSummary(math.nan, math.nan, math.nan, 0)
    best = {
        m.key: best_rows([missing if s is None else s[m.key] for s in scores], m)
        for m in plan.metrics
    }
    for i, (c, s) in enumerate(zip(plan.controllers, scores, strict=True)):
        cells = []
        expected = len(c.specs) if c.is_method else len(plan.seeds)
        for m in plan.metrics:
            text = "not run yet" if s is None else cell_text(s[m.key])
            if s is not None and 0 < s[m.key].n < expected:
                text += f" ({s[m.key].n} of {expected})"  # the others have no value
            cells.append(f"**{text}**" if i in best[m.key] else text)
        name = c.label + (f" ({len(c.specs)} training seeds, IQM)" if c.is_method else "")
        lines.append("| " + " | ".join([name, *cells]) + " |")
    return "\n".join(lines)


def curve(
    plan: Plan,
    axis: Axis,
    controller: Controller,
    episodes: Mapping[str, Any],
    metrics: Sequence[EpisodeMetric] | None = None,
) -> list[dict[str, MetricSummary] | None]:
    """The controller's ``metrics`` (default: the plan's curve metrics) at each level of
    ``axis`` (``None``: not run yet)."""
    return [
        score(
            plan,
            controller,
            axis.scenario,
            {**axis.env, axis.option: level},
            axis.seeds,
            episodes,
            plan.curve_metrics if metrics is None else metrics,
        )
        for level in axis.levels
    ]


def plot_axis(plan: Plan, axis: Axis, episodes: Mapping[str, Any], path: Path) -> Path:
    """One figure per robustness axis: a panel per curve metric, a line per controller,
    its interval as a band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = [float(v) for v in axis.levels]
    n = len(plan.curve_metrics)
    cols = min(n, 4)
    grid_rows = math.ceil(n / cols)
    fig, grid = plt.subplots(grid_rows, cols, figsize=(4.2 * cols, 3.3 * grid_rows + 1.0))
    panels = np.atleast_1d(grid).ravel()
    for extra in panels[n:]:
        extra.set_visible(False)
    cmap = plt.get_cmap("tab10")
    for k, c in enumerate(plan.controllers):
        pairs = sorted(zip(levels, curve(plan, axis, c, episodes)), key=lambda xp: xp[0])
        found = [(x, p) for x, p in pairs if p is not None]
        if not found:
            continue
        xs, points = [x for x, _ in found], [p for _, p in found]
        style = "-" if k < 10 else "--"
        for j, m in enumerate(plan.curve_metrics):
            ax = panels[j]
            mean = [p[m.key].mean for p in points]
            ax.plot(xs, mean, style, marker="o", ms=3, color=cmap(k % 10), label=c.label)
            ax.fill_between(
                xs,
                [p[m.key].low for p in points],
                [p[m.key].high for p in points],
                color=cmap(k % 10),
                alpha=0.12,
                linewidth=0,
            )
    for j, m in enumerate(plan.curve_metrics):
        ax = panels[j]
        ax.set_xlabel(axis.label)
        ax.set_title(m.label + _arrow(m), fontsize=9)
        ax.grid(alpha=0.3)
    handles, labels = panels[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8)
    n_rows = math.ceil(len(labels) / 6)
    env = ", ".join(f"{k}={v}" for k, v in axis.env.items())
    fig.suptitle(
        f"{axis.option} on {axis.scenario} ({env}; {len(axis.seeds)} seeds per point)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, (0.25 * n_rows + 0.2) / fig.get_figheight(), 1, 0.96))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def judge_claim(
    plan: Plan, claim: Claim, episodes: Mapping[str, Any]
) -> tuple[bool | None, list[str]]:
    """Whether the claim holds on its curve (``None`` until the curve is complete), and the
    evidence per level.

    It holds when, at every level, the controller keeps the lattice (final Distance-Matrix
    error at most ``max_dm_error``), ends as one swarm in a fraction of the episodes at
    most ``max_one_swarm_drop`` below its fraction at the first level (the unperturbed
    one), and never enters an obstacle.
    """
    axis = _axis(plan, claim.option)
    controller = next(c for c in plan.controllers if c.name == claim.controller)
    keys = [EPISODE_METRICS[k] for k in CLAIM_METRICS]
    points = curve(plan, axis, controller, episodes, keys)
    if any(p is None for p in points):
        return None, [f"{sum(p is None for p in points)} of {len(points)} levels not run yet"]
    done = [p for p in points if p is not None]
    base = done[0]["final_one_swarm"].mean
    holds, evidence = True, []
    for level, p in zip(axis.levels, done, strict=True):
        dm = p["final_distance_matrix_error"].mean
        one = p["final_one_swarm"].mean
        inside = p["robot_steps_inside_obstacle"].mean
        # 1e-9: a drop of exactly max_one_swarm_drop (1 − 1/3 in floats) is allowed.
        ok = (
            dm <= claim.max_dm_error
            and one >= base - claim.max_one_swarm_drop - 1e-9
            and inside == 0
        )
        holds &= ok
        evidence.append(
            f"{axis.option} = {level}: DM error {format_number(dm)}, "
            f"one swarm {format_number(one)}, "
            f"inside an obstacle {format_number(inside)}: {'ok' if ok else 'fails'}"
        )
    return holds, evidence


def _verdict(holds: bool | None) -> str:
    return "Not judged yet" if holds is None else ("Holds" if holds else "Fails")


def _axis(plan: Plan, option: str) -> Axis:
    return next(a for a in plan.axes if a.option == option)


def _env_text(env: Mapping[str, Any]) -> str:
    return ", ".join(f"`{k}={v}`" for k, v in env.items()) or "the defaults"


def format_page(
    plan: Plan,
    episodes: Mapping[str, Any],
    command: str,
    plots: Sequence[Path],
    frontier_plots: Sequence[Path] = (),
) -> str:
    """The markdown page (``docs/leaderboard.md``); ``plots`` are the robustness axes',
    ``frontier_plots`` the frontiers'."""
    commits = sorted({str(r.get("commit", "unknown")) for r in episodes.values()})
    lines = [
        "# Leaderboard",
        "",
        f"Written by `{command}` from the plan `{plan.source}`; the episodes are in "
        f"[`{plan.out / EPISODES_FILE}`]({_rel(plan.page, plan.out / EPISODES_FILE)}) "
        f"(run at commit {', '.join(commits)}). Do not edit by hand: change the plan and rerun.",
        "",
        "Each cell: one policy, mean [95 % percentile-bootstrap CI] over the evaluation seeds; "
        "a method of several training seeds, the IQM across them of each seed's mean, "
        "[95 % stratified bootstrap CI] (rliable). The best mean of each column is in bold. "
        "Every episode runs the policy through the PettingZoo API, from the same observations "
        "(no IDs, no shared frame but the goal direction). Metric definitions: "
        f"[evaluation.md]({_rel(plan.page, Path('docs/evaluation.md'))}#metrics).",
        "",
        *_completeness(plan, episodes),
        "Controllers:",
        "",
    ]
    loaded: dict[str, set[str]] = {}  # spec -> the fingerprints of the files its rows loaded
    for row in episodes.values():
        if row.get("fingerprint"):
            loaded.setdefault(row["spec"], set()).add(str(row["fingerprint"]))

    def spec_text(spec: str) -> str:
        files = sorted(f.removeprefix("sha256:")[:12] for f in loaded.get(spec, ()))
        return f"`{spec}`" + (f" (sha256 {', '.join(files)}…)" if files else "")

    for c in plan.controllers:
        lines.append(f"- **{c.label}**: " + ", ".join(spec_text(s) for s in c.specs))
    for scenario in plan.scenarios:
        lines += [
            "",
            f"## {scenario}",
            "",
            f"{_env_text(plan.env)}; evaluation seeds {', '.join(map(str, plan.seeds))}.",
            "",
            scenario_table(plan, scenario, episodes),
        ]
    if plan.axes:
        lines += ["", "## Robustness", ""]
        for axis, plot in zip(plan.axes, plots, strict=True):
            lines += [
                f"### {axis.label}",
                "",
                f"`{axis.option}` at {', '.join(map(str, axis.levels))} on `{axis.scenario}`, "
                f"{_env_text(axis.env)}, seeds {', '.join(map(str, axis.seeds))}.",
                "",
                f"![{axis.option}]({_rel(plan.page, plot)})",
                "",
            ]
    for claim in plan.claims:
        holds, evidence = judge_claim(plan, claim, episodes)
        lines += [
            f"### The claim: {claim.text}" if claim.text else "### A claim",
            "",
            f"**{_verdict(holds)}** for `{claim.controller}` over `{claim.option}`. "
            f"Rule (`training.leaderboard.judge_claim`): at every level, final Distance-Matrix "
            f"error ≤ {claim.max_dm_error}, a fraction of episodes ending as one swarm at most "
            f"{format_number(claim.max_one_swarm_drop)} below its value at `{claim.option}` = "
            f"{_axis(plan, claim.option).levels[0]}, and no robot-step inside an obstacle.",
            "",
            *(f"- {e}" for e in evidence),
            "",
        ]
    lines += frontier_section(plan, episodes, frontier_plots, _rel)
    return "\n".join(lines).rstrip() + "\n"


def _completeness(plan: Plan, episodes: Mapping[str, Any]) -> list[str]:
    keys = {
        episode_key(spec, sc, env, seed, plan.record_every)
        for sc, env, seeds in plan.cells()
        for c in plan.controllers
        for spec in c.specs
        for seed in seeds
    }
    missing = len(keys - set(episodes))
    if not missing:
        return []
    return [
        f"**Incomplete: {missing} of the plan's {len(keys)} episodes are not run yet** (the "
        "command goes on where it stopped when run again); their cells say so.",
        "",
    ]


def _rel(page: Path, target: Path) -> str:
    try:
        return str(target.resolve().relative_to(page.resolve().parent))
    except ValueError:
        return str(target)
