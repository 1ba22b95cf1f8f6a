"""The figures that ``swarm-env run``, ``swarm-env reproduce`` and the evaluation share."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from swarm_env.episode import EpisodeRecord
from swarm_env.metrics import SPLIT_HOLD_STEPS
from swarm_env.render import save_figure


def plot_neighbor_counts(
    records: Sequence[EpisodeRecord], path: Path, title: str, labels: Sequence[str] | None = None
) -> Path:
    """The paper's Fig. 8/11: number of robots with k = 0…6 neighbours at d_u over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(records)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 3.8), squeeze=False, sharey=False)
    cmap = plt.get_cmap("viridis")
    names: Sequence[str | None] = list(labels) if labels else [None] * n
    for ax, rec, lab in zip(axes[0], records, names, strict=True):
        hist = np.asarray(rec.neighbor_histogram)
        time_s = np.asarray(rec.t) * rec.dt
        for k in range(hist.shape[1]):
            ax.plot(time_s, hist[:, k], color=cmap(k / (hist.shape[1] - 1)), label=f"k = {k}")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("robots with k neighbours at d_u")
        if n > 1 or lab:
            ax.set_title(lab or f"{rec.scenario}, N = {rec.n_robots}, SB = {rec.sensing_radius:g}")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(loc="upper right", fontsize=8, ncol=2)
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_series(
    records: Sequence[EpisodeRecord],
    key: str,
    ylabel: str,
    path: Path,
    title: str,
    labels: Sequence[str] | None = None,
    smoothed: str | None = None,
    smoothed_label: str = "smoothed",
) -> Path:
    """One metric over time, one line per episode.

    ``key`` names a series of the records (an ``EpisodeRecord`` attribute, one value per
    recorded step). With ``smoothed`` (another such series, e.g. ``"n_components_smoothed"``)
    each episode's ``key`` is drawn thin and light as "raw" and its ``smoothed`` series bold
    in the same colour, labelled ``smoothed_label``, under a legend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, rec in enumerate(records):
        lab = labels[i] if labels else f"N = {rec.n_robots}"
        time_s = np.asarray(rec.t) * rec.dt
        if smoothed is None:
            ax.plot(time_s, getattr(rec, key), label=lab, drawstyle="steps-post")
            continue
        color = colors[i % len(colors)]
        one = len(records) == 1 and not labels  # one episode: the legend names raw / smoothed
        ax.plot(
            time_s,
            getattr(rec, key),
            color=color,
            alpha=0.35,
            linewidth=0.8,
            drawstyle="steps-post",
            label="raw" if one else f"{lab}, raw",
        )
        ax.plot(
            time_s,
            getattr(rec, smoothed),
            color=color,
            linewidth=2.2,
            drawstyle="steps-post",
            label=smoothed_label if one else f"{lab}, {smoothed_label}",
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(records) > 1 or labels or smoothed is not None:
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def smoothed_swarms_label(dt: float) -> str:
    """The legend of the smoothed swarm count: its hold rule (``metrics.debounced_counts``)."""
    hold = SPLIT_HOLD_STEPS
    return f"smoothed: a change counts once it lasts {hold} steps ({hold * dt:g} s)"
