"""Learning curves of training runs, one panel per TensorBoard scalar, one line per run.

    python scripts/learning_curves.py runs/fig7_attention_s0 runs/fig7_attention_s1 \
        runs/fig7_attention_s2 --out docs/results/learning_curves_attention.png

Each run folder's ``tb/`` is read (all its sessions, so a resumed run is one curve). The
default panels are the episode reward and the per-step reward terms that ``swarm-env
train`` logs (``rollout/ep_rew_mean``, ``reward_terms/*``), and the paper's measures
(``paper/*``) where a run logged them; ``--tags`` chooses others. A tag no run logged is
left out, with a note on stderr. Prints the last value of each tag per run.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from training.evaluation.report import read_learning_curves, save_figure
from training.sb3.callbacks import PAPER_KEYS

DEFAULT_TAGS = (
    "rollout/ep_rew_mean",
    "reward_terms/distance_matrix",
    "reward_terms/goal_progress",
    "reward_terms/safety",
    "reward_terms/obstacle_contact",
    "reward_terms/swarm",
    *PAPER_KEYS,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (with tb/)")
    parser.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS))
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    for run in args.runs:
        if not (run / "tb").is_dir():
            parser.error(f"{run} has no tb/ folder: not a swarm-env train run folder")
    panels: dict[str, dict[str, tuple]] = {}
    for tag in args.tags:
        curves = {run.name: read_learning_curves(run / "tb", tag) for run in args.runs}
        per_run = {name: next(iter(c.values())) for name, c in curves.items() if c}
        if per_run:
            panels[tag] = per_run
        else:
            print(f"no run logged {tag}; left out", file=sys.stderr)
    if not panels:
        parser.error("none of the tags was logged by these runs")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.8 * rows), squeeze=False)
    for ax, (tag, per_run) in zip(axes.flat, panels.items()):
        for name, (steps, values) in per_run.items():
            ax.plot(steps, values, label=name, lw=1)
            print(f"{tag:32s} {name:28s} step {steps[-1]:>10,d}  last {values[-1]:.4g}")
        ax.set_title(tag, fontsize=9)
        ax.set_xlabel("timesteps", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    print(save_figure(fig, args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
