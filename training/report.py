"""What ``swarm-env evaluate`` writes: tables (terminal, markdown, CSV, JSON) and plots.

Every output is made from an ``EvaluationResults`` alone; nothing here runs an episode.
``write_outputs`` writes them all into one folder.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.plots import plot_neighbor_counts
from swarm_env.episode import EpisodeRecord, write_json
from swarm_env.render import save_figure
from training.harness import METRICS, EvaluationResults, MetricSpec, MetricSummary

TB_REWARD_TAG = "rollout/ep_rew_mean"


def _fmt(x: float) -> str:
    """A number in a table: about three significant digits, no exponent for usual values."""
    if not math.isfinite(x):
        return "—" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    a = abs(x)
    if a >= 100:
        return f"{x:.1f}"
    if a >= 1 or a == 0:
        return f"{x:.2f}"
    if a >= 0.01:
        return f"{x:.3f}"
    return f"{x:.2e}"


def _cell(v: MetricSummary) -> str:
    if v.n == 0:
        return "—"
    return f"{_fmt(v.mean)} [{_fmt(v.low)}, {_fmt(v.high)}]"


def _metric_label(m: MetricSpec, n_seeds: int, n: set[int]) -> str:
    arrow = {"higher": " ↑", "lower": " ↓"}.get(m.better, "")
    label = m.label + arrow
    if n and n != {n_seeds}:  # some episodes had no value: say over how many
        label += " (n = " + "/".join(str(k) for k in sorted(n)) + f" of {n_seeds})"
    return label


def table_rows(results: EvaluationResults, scenario: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one scenario's table: one row per metric, one column per policy."""
    header = ["metric", *results.policies]
    rows = []
    for m in METRICS:
        values = [results.get(p, scenario, m.key) for p in results.policies]
        ns = {v.n for v in values}
        rows.append([_metric_label(m, len(results.seeds), ns), *(_cell(v) for v in values)])
    return header, rows


def _ci_note(results: EvaluationResults) -> str:
    ci = results.ci
    return (
        f"mean [{ci['confidence']:.0%} CI] over {len(results.seeds)} seeds "
        f"({', '.join(map(str, results.seeds))}); CI: {ci['method']}, "
        f"{ci['n_resamples']} resamples, generator seed {ci['seed']}"
    )


def _env_note(results: EvaluationResults) -> str:
    kw = results.env_kwargs
    return ", ".join(f"{k}={v}" for k, v in sorted(kw.items())) or "env defaults"


def format_text(results: EvaluationResults) -> str:
    """The results as plain-text tables for the terminal, one per scenario."""
    out = io.StringIO()
    for scenario in results.scenarios:
        header, rows = table_rows(results, scenario)
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
        out.write(f"\n== {scenario} ({_env_note(results)})\n")
        line = "  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip()
        out.write(line + "\n" + "-" * len(line) + "\n")
        for r in rows:
            out.write("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() + "\n")
    out.write(f"\n{_ci_note(results)}\n")
    return out.getvalue()


def format_markdown(results: EvaluationResults) -> str:
    """The results as a markdown document, one table per scenario."""
    out = io.StringIO()
    out.write("# Evaluation results\n\n")
    out.write(f"Policies: {', '.join(f'`{p}`' for p in results.policies)}. ")
    out.write(f"Env: {_env_note(results)}.\n\n")
    out.write(f"Each cell: {_ci_note(results)}. ↑/↓: higher/lower is better.\n")
    for scenario in results.scenarios:
        header, rows = table_rows(results, scenario)
        out.write(f"\n## {scenario}\n\n")
        out.write("| " + " | ".join(header) + " |\n")
        out.write("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|\n")
        for r in rows:
            out.write("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |\n")
    return out.getvalue()


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Rows of dicts as CSV (columns from the first row); NaN written as an empty cell."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        if not rows:
            return path
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: "" if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}
            )
    return path


# ---- plots ------------------------------------------------------------------------------------
def mean_record(records: Sequence[EpisodeRecord]) -> EpisodeRecord:
    """An ``EpisodeRecord`` whose neighbour histogram is the mean over ``records`` (same t)."""
    first = records[0]
    if any(r.t != first.t for r in records):
        raise ValueError("records to average must share their recorded steps")
    rec = EpisodeRecord(first.scenario, first.n_robots, first.sensing_radius, -1, first.dt)
    rec.t = list(first.t)
    rec.neighbor_histogram = np.mean([r.neighbor_histogram for r in records], axis=0).tolist()
    return rec


def plot_fig8(results: EvaluationResults, out: Path) -> list[Path]:
    """Per scenario, the paper's Fig. 8 (robots with k = 0…6 neighbours at d_u over time),
    one panel per policy, each the mean over seeds."""
    paths = []
    for scenario in results.scenarios:
        recs = [mean_record(results.records[(p, scenario)]) for p in results.policies]
        n = len(results.seeds)
        labels = [f"{p} (mean of {n} seed{'s' if n > 1 else ''})" for p in results.policies]
        first = recs[0]
        title = f"{scenario}, N = {first.n_robots}, SB = {first.sensing_radius:g} d_u"
        paths.append(plot_neighbor_counts(recs, out / f"fig8_{scenario}.png", title, labels=labels))
    return paths


def plot_metrics(results: EvaluationResults, out: Path) -> list[Path]:
    """Per scenario, one panel per metric: each policy's mean with its CI as an error bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    n_cols = 5
    n_rows = math.ceil(len(METRICS) / n_cols)
    x = np.arange(len(results.policies))
    colors = plt.get_cmap("tab10")
    for scenario in results.scenarios:
        fig, axes = plt.subplots(
            n_rows, n_cols, figsize=(3.4 * n_cols, 2.9 * n_rows), squeeze=False
        )
        for ax, m in zip(axes.flat, METRICS):
            values = [results.get(p, scenario, m.key) for p in results.policies]
            if all(v.n == 0 for v in values):  # e.g. no episode reached 90% arrival
                ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
            for i, v in enumerate(values):
                if v.n == 0:
                    continue
                err = [[v.mean - v.low], [v.high - v.mean]]
                ax.errorbar([i], [v.mean], yerr=err, fmt="o", capsize=4, color=colors(i % 10), ms=5)
            arrow = {"higher": " (↑)", "lower": " (↓)"}.get(m.better, "")
            ax.set_title(m.label + arrow, fontsize=9)
            ax.set_xticks(x, results.policies, rotation=20, fontsize=8)
            ax.set_xlim(-0.6, len(results.policies) - 0.4)
            ax.grid(alpha=0.3, axis="y")
        for ax in list(axes.flat)[len(METRICS) :]:
            ax.set_visible(False)
        fig.suptitle(
            f"{scenario}: mean and {results.ci['confidence']:.0%} bootstrap CI over "
            f"{len(results.seeds)} seeds"
        )
        paths.append(save_figure(fig, out / f"metrics_{scenario}.png", dpi=100))
    return paths


def read_learning_curves(
    logdir: Path, tag: str = TB_REWARD_TAG
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Scalar ``tag`` (default ``rollout/ep_rew_mean``) per TensorBoard run under ``logdir``.

    A run is a folder holding ``events.out.tfevents.*`` files (SB3 writes one per run, e.g.
    ``PPO_1/``); it is read with tensorboard's ``EventAccumulator``, all events kept.
    Returns run name (its path relative to ``logdir``) -> (steps, values), sorted by step;
    runs without the tag are left out.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dirs = sorted({p.parent for p in logdir.rglob("events.out.tfevents.*")})
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for run in run_dirs:
        acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
        acc.Reload()
        if tag not in acc.Tags().get("scalars", []):
            continue
        events = acc.Scalars(tag)
        steps = np.array([e.step for e in events], dtype=np.int64)
        values = np.array([e.value for e in events], dtype=np.float64)
        order = np.argsort(steps, kind="stable")
        name = str(run.relative_to(logdir)) if run != logdir else logdir.name
        curves[name] = (steps[order], values[order])
    return curves


def plot_learning_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]], path: Path, tag: str = TB_REWARD_TAG
) -> Path:
    """Learning curves: ``tag`` against environment timesteps, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for name, (steps, values) in curves.items():
        # Markers where there are few points: a run of one rollout is a single point.
        ax.plot(steps, values, label=name, marker="o" if len(steps) < 30 else None, ms=3)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(tag)
    ax.set_title("learning curves (TensorBoard)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


# ---- writing everything -----------------------------------------------------------------------
def output_names(scenarios: Sequence[str], plots: bool = True) -> list[str]:
    """The files ``write_outputs`` writes into its folder, so a command can check them
    before any work (``swarm_env.clitools.check_targets``)."""
    names = ["results.md", "results.csv", "episodes.csv", "results.json"]
    if plots:
        names += [f"{kind}_{s}.png" for s in scenarios for kind in ("fig8", "metrics")]
    return names


def write_outputs(results: EvaluationResults, out: Path, plots: bool = True) -> list[Path]:
    """Write ``results.md``, ``results.csv`` (summary), ``episodes.csv`` (one row per
    episode), ``results.json`` and, with ``plots``, ``fig8_<scenario>.png`` and
    ``metrics_<scenario>.png`` into ``out``. Returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    md = out / "results.md"
    md.write_text(format_markdown(results), encoding="utf-8")
    written.append(md)
    written.append(write_csv(out / "results.csv", results.summary_rows()))
    written.append(write_csv(out / "episodes.csv", results.episodes))
    written.append(write_json(out / "results.json", results.to_json()))
    if plots:
        written += plot_fig8(results, out)
        written += plot_metrics(results, out)
    return written
