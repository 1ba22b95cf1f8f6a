"""What ``swarm-env evaluate`` writes: tables (terminal, markdown, CSV, JSON) and plots.

Every output is made from an ``EvaluationResults`` alone; nothing here runs an episode.
``write_outputs`` writes them all into one folder.
"""

from __future__ import annotations

import csv
import io
import math
import re
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.plots import plot_neighbor_counts
from swarm_env.episode import EpisodeRecord, write_json
from swarm_env.registry import EpisodeMetric
from swarm_env.render import save_figure
from swarm_env.tables import format_interval
from training.evaluation.harness import EvaluationResults, MetricSummary

TB_REWARD_TAG = "rollout/ep_rew_mean"


def _cell(v: MetricSummary) -> str:
    """``mean [low, high]`` as on every page (``swarm_env.tables``)."""
    return format_interval(v.mean, v.low, v.high, v.n)


def _metric_label(m: EpisodeMetric, n_seeds: int, n: set[int]) -> str:
    arrow = {"higher": " ↑", "lower": " ↓"}.get(m.better, "")
    label = m.label + arrow
    if n and n != {n_seeds}:  # some episodes had no value: say over how many
        label += " (n = " + "/".join(str(k) for k in sorted(n)) + f" of {n_seeds})"
    return label


def column_header(results: EvaluationResults, name: str) -> str:
    """A table's column header: the policy's name, or ``METHOD (IQM, K training seeds)``."""
    if name in results.methods:
        return f"{name} (IQM, {len(results.methods[name])} training seeds)"
    return name


def table_rows(results: EvaluationResults, scenario: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one scenario's table: one row per metric, one column per policy
    or method (``EvaluationResults.columns``). A policy's cell is its mean [CI] over the
    evaluation seeds; a method's the IQM [CI] across its training seeds, with ``(k of K
    seeds)`` when only k of its K seeds have a value."""
    columns = results.columns
    header = ["metric", *(column_header(results, c) for c in columns)]
    rows = []
    for m in results.metrics:
        cells, ns = [], set()
        for c in columns:
            v = results.get(c, scenario, m.key)
            cell = _cell(v)
            if c in results.methods:
                k = len(results.methods[c])
                if v.n not in (0, k):  # some training seeds had no value
                    cell += f" ({v.n} of {k} seeds)"
            else:
                ns.add(v.n)
            cells.append(cell)
        rows.append([_metric_label(m, len(results.seeds), ns), *cells])
    return header, rows


def seed_table_rows(
    results: EvaluationResults, scenario: str, method: str
) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one method's per-seed table: one column per training seed, each
    cell its mean [CI] over the evaluation seeds."""
    members = results.methods[method]
    header = ["metric", *members]
    rows = []
    for m in results.metrics:
        values = [results.summary[(p, scenario, m.key)] for p in members]
        label = _metric_label(m, len(results.seeds), {v.n for v in values})
        rows.append([label, *(_cell(v) for v in values)])
    return header, rows


def _seeds_text(seeds: Sequence[int]) -> str:
    plural = "s" if len(seeds) != 1 else ""
    return f"{len(seeds)} evaluation seed{plural} ({', '.join(map(str, seeds))})"


def _ci_note(results: EvaluationResults) -> str:
    """What each kind of cell is, and how its interval was computed."""
    ci = results.ci
    note = (
        f"mean [{ci['confidence']:.0%} CI] over {_seeds_text(results.seeds)}; CI: "
        f"{ci['method']}, {ci['n_resamples']} resamples, generator seed {ci['seed']}"
    )
    if not results.methods:
        return note
    agg = results.aggregate_ci
    ks = sorted({len(v) for v in results.methods.values()})
    k = "/".join(map(str, ks))
    return (
        f"policies: {note}. Methods ({', '.join(results.methods)}): {k} training seeds, IQM, "
        f"{agg['confidence']:.0%} stratified bootstrap CI (rliable, {agg['n_resamples']} "
        f"resamples, generator seed {agg['seed']}) of each training seed's mean over the "
        f"{len(results.seeds)} evaluation seeds; per-seed tables below"
    )


def _env_note(results: EvaluationResults) -> str:
    kw = results.env_kwargs
    return ", ".join(f"{k}={v}" for k, v in sorted(kw.items())) or "env defaults"


def _text_table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip()
    out = [line, "-" * len(line)]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join(out) + "\n"


def format_text(results: EvaluationResults) -> str:
    """The results as plain-text tables for the terminal, one per scenario (and, for each
    method, one of its training seeds)."""
    out = io.StringIO()
    for scenario in results.scenarios:
        out.write(f"\n== {scenario} ({_env_note(results)})\n")
        out.write(_text_table(*table_rows(results, scenario)))
        for method in results.methods:
            n = len(results.seeds)
            out.write(
                f"\n-- {scenario}, {method} per training seed "
                f"(mean [CI] over the {n} evaluation seeds)\n"
            )
            out.write(_text_table(*seed_table_rows(results, scenario, method)))
    out.write(f"\n{_ci_note(results)}\n")
    return out.getvalue()


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    out = "| " + " | ".join(header) + " |\n"
    out += "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|\n"
    for r in rows:
        out += "| " + " | ".join(c.replace("|", "\\|") for c in r) + " |\n"
    return out


def source_commit() -> str:
    """The short commit of the code that runs (``git rev-parse --short HEAD`` in this
    package's checkout), or ``"unknown"`` outside a git checkout."""
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def format_markdown(results: EvaluationResults, provenance: Mapping[str, str] | None = None) -> str:
    """The results as a markdown document, one table per scenario, and per method a table
    of its training seeds; ``provenance`` (``command``, ``commit``) heads it if given."""
    out = io.StringIO()
    out.write("# Evaluation results\n\n")
    if provenance:
        out.write(f"Written by `{provenance['command']}` at commit {provenance['commit']}.\n\n")
    out.write(f"Policies: {', '.join(f'`{p}`' for p in results.policies)}. ")
    if results.methods:
        out.write(
            "Methods: "
            + "; ".join(
                f"`{m}` = {', '.join(f'`{p}`' for p in members)}"
                for m, members in results.methods.items()
            )
            + ". "
        )
    out.write(f"Env: {_env_note(results)}.\n\n")
    out.write(f"Each cell: {_ci_note(results)}. ↑/↓: higher/lower is better.\n")
    for scenario in results.scenarios:
        out.write(f"\n## {scenario}\n\n")
        out.write(_md_table(*table_rows(results, scenario)))
        for method in results.methods:
            out.write(f"\n### {scenario}: `{method}` per training seed\n\n")
            out.write(
                f"Each cell: mean [{results.ci['confidence']:.0%} CI] over "
                f"{_seeds_text(results.seeds)}.\n\n"
            )
            out.write(_md_table(*seed_table_rows(results, scenario, method)))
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


def _records_of(results: EvaluationResults, name: str, scenario: str) -> list[EpisodeRecord]:
    """The episodes of a policy, or of every training seed of a method."""
    members = results.methods.get(name, [name])
    return [r for p in members for r in results.records[(p, scenario)]]


def tick_label(label: str, width: int = 14) -> str:
    """A plot label wrapped onto lines of about ``width`` characters, breaking at ``/``,
    ``_``, ``-`` or spaces where it can, so that long names do not run into each other."""
    lines: list[str] = []
    line = ""
    for piece in re.split(r"(?<=[/_\- ])", label):
        while len(piece) > width:  # a piece too long for a line of its own: cut it
            if line:
                lines.append(line)
                line = ""
            lines.append(piece[:width])
            piece = piece[width:]
        if line and len(line) + len(piece) > width:
            lines.append(line)
            line = ""
        line += piece
    if line:
        lines.append(line)
    return "\n".join(lines)


def plot_fig8(results: EvaluationResults, out: Path) -> list[Path]:
    """Per scenario, the paper's Fig. 8 (robots with k = 0…6 neighbours at d_u over time),
    one panel per policy or method, each the mean over its episodes (a method's: over
    every episode of every training seed)."""
    paths = []
    n = len(results.seeds)
    for scenario in results.scenarios:
        recs, labels = [], []
        for c in results.columns:
            recs.append(mean_record(_records_of(results, c, scenario)))
            if c in results.methods:
                k = len(results.methods[c])
                labels.append(f"{results.label(c)} (mean of {k} training seeds × {n} episodes)")
            else:
                labels.append(f"{results.label(c)} (mean of {n} seed{'s' if n > 1 else ''})")
        first = recs[0]
        title = f"{scenario}, N = {first.n_robots}, SB = {first.sensing_radius:g} d_u"
        paths.append(plot_neighbor_counts(recs, out / f"fig8_{scenario}.png", title, labels=labels))
    return paths


def plot_metrics(results: EvaluationResults, out: Path) -> list[Path]:
    """Per scenario, one panel per metric: each policy's mean with its CI over the
    evaluation seeds as an error bar; each method's IQM with its stratified bootstrap CI
    across training seeds (a square), and its training seeds' means as small dots. The
    x labels are the policies' plot labels (``EvaluationResults.label``), wrapped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    n_cols = 5
    n_rows = math.ceil(len(results.metrics) / n_cols)
    columns = results.columns
    x = np.arange(len(columns))
    ticks = [tick_label(results.label(c)) for c in columns]
    tick_lines = max(t.count("\n") + 1 for t in ticks)
    colors = plt.get_cmap("tab10")
    for scenario in results.scenarios:
        fig, axes = plt.subplots(
            n_rows,
            n_cols,
            figsize=(
                max(3.4, 0.75 * len(columns) + 1.2) * n_cols,
                (2.5 + 0.16 * tick_lines) * n_rows,
            ),
            squeeze=False,
        )
        for ax, m in zip(axes.flat, results.metrics):
            values = [results.get(c, scenario, m.key) for c in columns]
            if all(v.n == 0 for v in values):  # e.g. no episode reached 90% arrival
                ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
            for i, (c, v) in enumerate(zip(columns, values)):
                color = colors(i % 10)
                if c in results.methods:
                    seed_means = [
                        results.summary[(p, scenario, m.key)].mean for p in results.methods[c]
                    ]
                    ax.plot(
                        [i + 0.18] * len(seed_means), seed_means, ".", color=color, ms=4, alpha=0.7
                    )
                if v.n == 0:
                    continue
                err = [[v.mean - v.low], [v.high - v.mean]]
                marker = "s" if c in results.methods else "o"
                ax.errorbar([i], [v.mean], yerr=err, fmt=marker, capsize=4, color=color, ms=5)
            arrow = {"higher": " (↑)", "lower": " (↓)"}.get(m.better, "")
            ax.set_title(m.label + arrow, fontsize=9)
            ax.set_xticks(x, ticks, fontsize=7)
            ax.set_xlim(-0.6, len(columns) - 0.4)
            ax.grid(alpha=0.3, axis="y")
        for ax in list(axes.flat)[len(results.metrics) :]:
            ax.set_visible(False)
        fig.suptitle(_plot_note(results, scenario), fontsize=10)
        fig.tight_layout()
        paths.append(save_figure(fig, out / f"metrics_{scenario}.png", dpi=100))
    return paths


def _plot_note(results: EvaluationResults, scenario: str) -> str:
    conf = f"{results.ci['confidence']:.0%}"
    n = len(results.seeds)
    note = f"{scenario}: circles, mean and {conf} bootstrap CI over {n} evaluation seeds"
    if results.methods:
        ks = "/".join(map(str, sorted({len(v) for v in results.methods.values()})))
        note += (
            f"\nsquares: IQM across {ks} training seeds, {conf} stratified bootstrap CI "
            "(rliable); dots: each training seed's mean"
        )
    return note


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
def output_names(
    scenarios: Sequence[str], plots: bool = True, aggregate: bool = False
) -> list[str]:
    """The files ``write_outputs`` writes into its folder (``aggregate``: with methods of
    several training seeds), so a command can check them before any work
    (``swarm_env.clitools.check_targets``)."""
    names = ["results.md", "results.csv", "episodes.csv", "results.json"]
    if aggregate:
        names.append("aggregate.csv")
    if plots:
        names += [f"{kind}_{s}.png" for s in scenarios for kind in ("fig8", "metrics")]
    return names


def write_outputs(
    results: EvaluationResults,
    out: Path,
    plots: bool = True,
    provenance: Mapping[str, str] | None = None,
) -> list[Path]:
    """Write ``results.md``, ``results.csv`` (summary per policy), ``episodes.csv`` (one row
    per episode), ``results.json``, ``aggregate.csv`` (per method: the IQM across its
    training seeds; only if there are methods) and, with ``plots``,
    ``fig8_<scenario>.png`` and ``metrics_<scenario>.png`` into ``out``. ``provenance``
    (``command``: the command line, ``commit``: ``source_commit()``) is recorded at the head
    of ``results.md`` and in ``results.json``. Returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    md = out / "results.md"
    md.write_text(format_markdown(results, provenance), encoding="utf-8")
    written.append(md)
    written.append(write_csv(out / "results.csv", results.summary_rows()))
    written.append(write_csv(out / "episodes.csv", results.episodes))
    written.append(write_json(out / "results.json", {**(provenance or {}), **results.to_json()}))
    if results.methods:
        written.append(write_csv(out / "aggregate.csv", results.aggregate_rows()))
    if plots:
        written += plot_fig8(results, out)
        written += plot_metrics(results, out)
    return written
