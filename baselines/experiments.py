"""The main job (``swarm-env run``) and the paper's experiments (``swarm-env reproduce``).

``swarm-env run`` runs the rule policy on one scenario and writes, into an output folder it
names: a video of the episode, the paper's Fig. 8 plot (robots with k = 0…6 neighbours at
d_u over time), the number of swarms over time, and a metrics summary (JSON, and a short
table on the terminal).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.lee_chong import LeeChongPolicy
from swarm_env.episode import EpisodeRecord, run_episode, to_jsonable
from swarm_env.render import save_figure
from swarm_env.scenarios import SCENARIOS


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
) -> Path:
    """One metric over time, one line per episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i, rec in enumerate(records):
        lab = labels[i] if labels else f"N = {rec.n_robots}"
        ax.plot(np.asarray(rec.t) * rec.dt, getattr(rec, key), label=lab, drawstyle="steps-post")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(records) > 1 or labels:
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def print_summary(summary: dict[str, Any]) -> None:
    rows = [
        ("steps", summary["steps"]),
        ("mean neighbours at d_u (final)", f"{summary['final_mean_neighbors_at_du']:.2f}"),
        ("robots with k=0..6 at d_u (final)", summary["final_neighbor_histogram"]),
        ("Distance-Matrix error (final)", f"{summary['final_distance_matrix_error']:.4f}"),
        ("swarms: final / max", f"{summary['final_n_components']} / {summary['max_n_components']}"),
        ("split / merge events", f"{summary['splits']} / {summary['merges']}"),
        ("obstacle contacts", summary["obstacle_contacts"]),
        ("robot-steps inside an obstacle", summary["robot_steps_inside_obstacle"]),
        ("min pair distance", f"{summary['min_pair_distance']:.3f}"),
        ("goal progress (mean, d_u)", f"{summary['final_goal_progress']:.2f}"),
        ("arrived (fraction past goal line)", f"{summary['final_arrival_fraction']:.2f}"),
        ("time to 90% arrival (s)", _fmt_or_never(summary["time_to_90pct_arrival_s"], "{:.1f}")),
        ("episode reward per robot", f"{summary['episode_reward_per_robot']:.1f}"),
    ]
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


def _fmt_or_never(value: float | None, fmt: str) -> str:
    """``value`` formatted, or "never" for None (the event did not happen)."""
    return "never" if value is None else fmt.format(value)


# ---- swarm-env run -------------------------------------------------------------------------
def run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm-env run",
        description="Run the paper's rule controller on one scenario and write its figures.",
    )
    p.add_argument("--scenario", default="fig7", choices=sorted(SCENARIOS))
    p.add_argument("--n-robots", type=int, default=100)
    p.add_argument("--sensing-radius", type=float, default=None, help="SB (default 3.5 d_u)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-cycles", type=int, default=None, help="steps (default: 1000)")
    p.add_argument("--activation", default="synchronous", choices=["synchronous", "asynchronous"])
    p.add_argument("--frame", default="goal", choices=["goal", "random"])
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/...)")
    p.add_argument("--video", default="gif", choices=["gif", "mp4", "none"])
    p.add_argument("--frame-every", type=int, default=5, help="render every k-th step")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run_main(argv: Sequence[str] | None = None) -> int:
    args = run_parser().parse_args(argv)
    env_kwargs: dict[str, Any] = {
        "scenario": args.scenario,
        "n_robots": args.n_robots,
        "activation": args.activation,
        "frame": args.frame,
    }
    if args.sensing_radius is not None:
        env_kwargs["sensing_radius"] = args.sensing_radius
    if args.max_cycles is not None:
        env_kwargs["max_cycles"] = args.max_cycles
    out = args.out or Path("runs") / f"run-{args.scenario}-n{args.n_robots}-seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    frame_every = 0 if args.video == "none" else max(1, args.frame_every)
    try:
        rec, frames = run_episode(
            env_kwargs,
            args.seed,
            LeeChongPolicy,
            frame_every=frame_every,
            progress=not args.no_progress,
        )
    except ValueError as e:
        print(f"swarm-env run: {e}", file=sys.stderr)
        return 2
    written = []
    if frames:
        from swarm_env.render import save_video

        fps = max(1, round(10 / frame_every * 2))  # twice real time
        written.append(save_video(frames, out / f"episode.{args.video}", fps=fps))
    title = f"{rec.scenario}, N = {rec.n_robots}, SB = {rec.sensing_radius:g} d_u, seed {args.seed}"
    written.append(plot_neighbor_counts([rec], out / "fig8_neighbors_at_du.png", title))
    written.append(
        plot_series([rec], "n_components", "number of swarms", out / "swarms.png", title)
    )
    summary = rec.summary()
    (out / "metrics.json").write_text(
        json.dumps(to_jsonable({"summary": summary, "series": rec.__dict__}), indent=1)
    )
    written.append(out / "metrics.json")
    print(f"\nLee-Chong rule policy: {title}")
    print_summary(summary)
    print(f"\nwrote {out}/: " + ", ".join(p.name for p in written))
    return 0


# ---- swarm-env reproduce -------------------------------------------------------------------
PAPER_CLAIMS = {
    "lattice": (
        '§5, Fig. 8: "during the first 10 sec., each robot generated an equilateral triangle '
        "of a side length of d_u with their neighbors, which resulted in a significant "
        'increase of the number of neighbors at a distance of d_u"'
    ),
    "split": (
        '§5, Fig. 7(b): "some of the robots detect an obstacle that forces the swarm split '
        'into two groups"'
    ),
    "merge": ('§5, Fig. 8: "the multiple groups were re-united ... maintaining a single swarm"'),
    "pass": '§5, Fig. 7(f): "the robots successfully pass through the obstacles"',
    "scale": (
        '§5: "the proposed algorithm is scalable" (Fig. 8 with 80, 100 and 120 robots over '
        "the same environment)"
    ),
    "fig9": (
        '§5, Fig. 9: "Due to one continuously moving obstacle, two swarms traded robots '
        'with each other"'
    ),
    "sb_small": (
        '§5, Fig. 10(a), SB = 2 d_u: "only the leading edge of the swarm detected the '
        'obstacles ... Other robots were split into three swarms"'
    ),
    "sb_large": (
        '§5, Fig. 10(d), SB = 100 d_u: "a single swarm was maintained, since all the robots '
        'were able to observe the obstacles from a long distance"'
    ),
    "fluctuation": (
        '§5, Fig. 11: "The larger SB has each robot, the less fluctuation occurs in the '
        'number of neighbor robots at d_u"'
    ),
}


def fluctuation(rec: EpisodeRecord, after_s: float = 10.0) -> float:
    """Fluctuation of the neighbour counts (Fig. 11): the mean over k = 0..6 of the standard
    deviation over time (t >= ``after_s``, once the lattice has formed) of the number of
    robots with k neighbours at d_u, divided by N."""
    hist = np.asarray(rec.neighbor_histogram, dtype=float)
    keep = np.asarray(rec.t) * rec.dt >= after_s
    return float(hist[keep].std(axis=0).mean() / rec.n_robots)


def montage(frames: Sequence[np.ndarray], path: Path, columns: int = 3) -> Path:
    """Frames side by side in a grid (like the panels (a)-(f) of the paper's Fig. 7)."""
    import imageio.v3 as iio

    h, w, _ = frames[0].shape
    rows = -(-len(frames) // columns)
    grid = np.full((rows * h, columns * w, 3), 255, dtype=np.uint8)
    for k, f in enumerate(frames):
        r, c = divmod(k, columns)
        grid[r * h : (r + 1) * h, c * w : (c + 1) * w] = f
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, grid)
    return path


def panel_frames(frames: Sequence[np.ndarray], n: int = 6) -> list[np.ndarray]:
    """``n`` frames evenly spaced over an episode."""
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    return [frames[i] for i in idx]


def reproduce_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm-env reproduce",
        description="Rerun the paper's simulations (§5: Figs. 7-11) with the rule policy and "
        "write docs/reproduction.md with figures and a table of claims vs measurements.",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--max-cycles", type=int, default=1000)
    p.add_argument("--out", type=Path, default=Path("docs"), help="where reproduction.md goes")
    p.add_argument("--quick", action="store_true", help="one seed, 300 steps (a smoke test)")
    p.add_argument("--no-progress", action="store_true")
    return p


def reproduce_main(argv: Sequence[str] | None = None) -> int:
    args = reproduce_parser().parse_args(argv)
    seeds = args.seeds[:1] if args.quick else args.seeds
    steps = 300 if args.quick else args.max_cycles
    figdir = args.out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    jobs: list[tuple[str, dict[str, Any], int]] = []
    for n in (80, 100, 120):
        jobs += [(f"fig7-n{n}", {"scenario": "fig7", "n_robots": n}, s) for s in seeds]
    jobs += [("fig9-n100", {"scenario": "fig9", "n_robots": 100}, s) for s in seeds]
    for sb in (2.0, 3.5, 6.0, 100.0):
        jobs += [
            (f"sb{sb:g}", {"scenario": "fig7", "n_robots": 100, "sensing_radius": sb}, s)
            for s in seeds
        ]
    records: dict[str, list[EpisodeRecord]] = {}
    frames_of: dict[str, list[np.ndarray]] = {}
    for name, kw, seed in tqdm(
        jobs, desc="paper experiments", unit="episode", disable=args.no_progress
    ):
        want_frames = seed == seeds[0] and name in ("fig7-n100", "fig9-n100", "sb2", "sb100")
        rec, frames = run_episode(
            {**kw, "max_cycles": steps}, seed, LeeChongPolicy, frame_every=10 if want_frames else 0
        )
        records.setdefault(name, []).append(rec)
        if want_frames:
            frames_of[name] = frames

    from swarm_env.render import save_video

    figures: dict[str, Path] = {}
    for name, frames in frames_of.items():
        figures[f"{name}-panels"] = montage(panel_frames(frames), figdir / f"{name}_panels.png")
    save_video(frames_of["fig7-n100"], figdir / "fig7_n100.gif", fps=10)
    save_video(frames_of["fig9-n100"], figdir / "fig9_n100.gif", fps=10)
    first = {name: recs[0] for name, recs in records.items()}
    figures["fig8"] = plot_neighbor_counts(
        [first["fig7-n80"], first["fig7-n100"], first["fig7-n120"]],
        figdir / "fig8_neighbors_n80_100_120.png",
        f"Fig. 8: neighbours at d_u in fig7 (seed {seeds[0]})",
        labels=["N = 80", "N = 100", "N = 120"],
    )
    figures["fig7-swarms"] = plot_series(
        [first["fig7-n80"], first["fig7-n100"], first["fig7-n120"]],
        "n_components",
        "number of swarms",
        figdir / "fig7_swarms.png",
        "Fig. 7: number of swarms over time",
        labels=["N = 80", "N = 100", "N = 120"],
    )
    figures["fig9"] = plot_neighbor_counts(
        [first["fig9-n100"]],
        figdir / "fig9_neighbors.png",
        f"Fig. 9: moving obstacle, N = 100 (seed {seeds[0]})",
    )
    figures["fig9-swarms"] = plot_series(
        [first["fig9-n100"]],
        "n_components",
        "number of swarms",
        figdir / "fig9_swarms.png",
        "Fig. 9: number of swarms over time",
        labels=["N = 100"],
    )
    sb_names = ["sb2", "sb3.5", "sb6", "sb100"]
    sb_labels = ["SB = 2 d_u", "SB = 3.5 d_u", "SB = 6 d_u", "SB = 100 d_u"]
    figures["fig11"] = plot_neighbor_counts(
        [first[n] for n in sb_names],
        figdir / "fig11_neighbors_by_sb.png",
        f"Fig. 11: neighbours at d_u by sensing boundary (seed {seeds[0]})",
        labels=sb_labels,
    )
    figures["fig10-swarms"] = plot_series(
        [first[n] for n in sb_names],
        "n_components",
        "number of swarms",
        figdir / "fig10_swarms_by_sb.png",
        "Fig. 10: number of swarms by SB",
        labels=sb_labels,
    )

    table = reproduction_table(records, seeds)
    summaries = {name: [to_jsonable(r.summary()) for r in recs] for name, recs in records.items()}
    (figdir / "reproduction.json").write_text(json.dumps(summaries, indent=1))
    md = reproduction_markdown(table, records, seeds, steps, figures, args)
    (args.out / "reproduction.md").write_text(md)
    print(md_table(table))
    print(f"\nwrote {args.out / 'reproduction.md'} and {figdir}/")
    return 0


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values))


def max_swarms_after(rec: EpisodeRecord, seconds: float = 10.0) -> int:
    """The largest number of swarms from ``seconds`` on (once the lattice has formed)."""
    counts = [c for t, c in zip(rec.t, rec.n_components) if t * rec.dt >= seconds]
    return max(counts, default=0)


def neighbors_at_time(rec: EpisodeRecord, seconds: float) -> float:
    """Mean neighbours at d_u at the first record at or after ``seconds``."""
    i = int(np.searchsorted(np.asarray(rec.t) * rec.dt, seconds))
    return rec.mean_neighbors_at_du[min(i, len(rec.t) - 1)]


Row = tuple[str, str, str, str]


def reproduction_table(records: dict[str, list[EpisodeRecord]], seeds: Sequence[int]) -> list[Row]:
    """Rows (claim key, what we measured, per-seed values, holds?). Thresholds are stated in
    the row text; each is the plainest reading of the paper's sentence."""

    def row(key: str, what: str, values: Sequence[Any], holds: bool, fmt: str = "{:.3g}") -> Row:
        text = ", ".join(fmt.format(v) if isinstance(v, float) else str(v) for v in values)
        return (key, what, text, "yes" if holds else "no")

    rows: list[Row] = []
    f100 = records["fig7-n100"]
    gain = [neighbors_at_time(r, 10.0) - r.mean_neighbors_at_du[0] for r in f100]
    rows.append(
        row(
            "lattice",
            "gain in mean neighbours at d_u from t = 0 to t = 10 s "
            "(fig7, N = 100; holds if > 1 for every seed)",
            gain,
            min(gain) > 1.0,
        )
    )
    split = [max_swarms_after(r) for r in f100]
    rows.append(
        row(
            "split",
            "largest number of swarms after t = 10 s (fig7, N = 100; holds if ≥ 2)",
            split,
            min(split) >= 2,
        )
    )
    final = [r.n_components[-1] for r in f100]
    rows.append(
        row(
            "merge",
            "number of swarms at the end (fig7, N = 100; holds if 1)",
            final,
            max(final) == 1,
        )
    )
    arrived = [r.arrival_fraction[-1] for r in f100]
    inside = sum(r.inside_obstacle for r in f100)
    rows.append(
        row(
            "pass",
            "fraction of robots past the goal line at the end (holds if ≥ 0.9 "
            f"and no robot ever inside an obstacle; robot-steps inside: {inside})",
            arrived,
            min(arrived) >= 0.9 and inside == 0,
        )
    )
    scale, ok = [], True
    for n in (80, 100, 120):
        recs = records[f"fig7-n{n}"]
        arr = [r.arrival_fraction[-1] for r in recs]
        ok = ok and min(arr) >= 0.9 and max(r.n_components[-1] for r in recs) == 1
        scale.append(
            f"N={n}: arrived {_mean(arr):.2f}, final swarms "
            f"{_mean([r.n_components[-1] for r in recs]):.1f}, final mean neighbours "
            f"{_mean([r.mean_neighbors_at_du[-1] for r in recs]):.2f}"
        )
    rows.append(
        row(
            "scale",
            "fig7 with 80 / 100 / 120 robots, means over seeds (holds if every "
            "run arrives (≥ 0.9) as one swarm)",
            scale,
            ok,
        )
    )
    f9 = records["fig9-n100"]
    traded = [
        f"max {max_swarms_after(r)}, end {r.n_components[-1]}, arrived {r.arrival_fraction[-1]:.2f}"
        for r in f9
    ]
    rows.append(
        row(
            "fig9",
            "fig9: largest number of swarms after 10 s, swarms and arrival at "
            "the end (holds if it splits (≥ 2) and ≥ 0.9 arrive)",
            traded,
            all(max_swarms_after(r) >= 2 and r.arrival_fraction[-1] >= 0.9 for r in f9),
        )
    )
    small = [max_swarms_after(r) for r in records["sb2"]]
    rows.append(
        row(
            "sb_small",
            "SB = 2: largest number of swarms after t = 10 s (holds if ≥ 3)",
            small,
            min(small) >= 3,
        )
    )
    large = [max_swarms_after(r) for r in records["sb100"]]
    rows.append(
        row(
            "sb_large",
            "SB = 100: largest number of swarms after t = 10 s (holds if 1)",
            large,
            max(large) == 1,
        )
    )
    names = ("sb2", "sb3.5", "sb6", "sb100")
    fl = [_mean([fluctuation(r) for r in records[n]]) for n in names]
    rows.append(
        row(
            "fluctuation",
            "fluctuation of the k-neighbour counts (std over t ≥ 10 s / N, "
            "mean over k and seeds) for SB = 2 / 3.5 / 6 / 100 (holds if it falls "
            "with SB)",
            fl,
            all(a > b for a, b in itertools.pairwise(fl)),
            "{:.4f}",
        )
    )
    return rows


def md_table(rows: Sequence[Row]) -> str:
    out = ["| the paper says | we measured | values (per seed) | holds? |", "|---|---|---|---|"]
    for key, what, values, holds in rows:
        out.append(f"| {PAPER_CLAIMS[key]} | {what} | {values} | **{holds}** |")
    return "\n".join(out)


def reproduction_markdown(
    rows: Sequence[Row],
    records: dict[str, list[EpisodeRecord]],
    seeds: Sequence[int],
    steps: int,
    figures: dict[str, Path],
    args: argparse.Namespace,
) -> str:
    def rel(p: Path) -> str:
        return str(p.relative_to(args.out))

    cmd = "swarm-env reproduce" + (" --quick" if args.quick else "")
    if not args.quick and list(args.seeds) != [0, 1, 2]:
        cmd += " --seeds " + " ".join(map(str, args.seeds))
    lines = [
        "# Reproduction of the paper's simulations (Lee & Chong 2008, §5)",
        "",
        f"Written by `{cmd}` (the rule policy `baselines.LeeChongPolicy` with its default "
        f"choices, {steps} steps = {steps * 0.1:g} s per episode, seeds {list(seeds)}). "
        "Nothing here is edited by hand: rerun the command to regenerate it. The paper's "
        "figures are not in its text; the text describes what they show, and that is what "
        "is measured. A claim that does not hold is reported as such: the world was not "
        "tuned to the story.",
        "",
        "Scenarios: `fig7` (static obstacles), `fig9` (one patrolling obstacle), see "
        "docs/environment.md. For Figs. 10-11 the paper's goal lies to the right; we use "
        "`fig7` (goal up) with SB = 2, 3.5, 6 and 100 d_u: the world has no preferred "
        "direction (tested), so this changes nothing but the picture's orientation.",
        "",
        "## Claims and measurements",
        "",
        md_table(rows),
        "",
        "Why the claims marked **no** fail, and what else the runs show: "
        "[reproduction_notes.md](reproduction_notes.md) (written by hand from these runs).",
        "",
        "## Figures",
        "",
        f"Fig. 7, N = 100 (seed {seeds[0]}), six moments of the episode (robots coloured by "
        "behaviour: blue maintenance, orange partition, green unification, red isolated):",
        "",
        f"![fig7 panels]({rel(figures['fig7-n100-panels'])})",
        "",
        f"![Fig. 8]({rel(figures['fig8'])})",
        "",
        f"![swarms]({rel(figures['fig7-swarms'])})",
        "",
        "Fig. 9, the moving obstacle:",
        "",
        f"![fig9 panels]({rel(figures['fig9-n100-panels'])})",
        "",
        f"![fig9]({rel(figures['fig9'])})",
        "",
        f"![fig9 swarms]({rel(figures['fig9-swarms'])})",
        "",
        "Figs. 10-11, the sensing boundary SB:",
        "",
        f"![SB = 2]({rel(figures['sb2-panels'])})",
        "",
        f"![SB = 100]({rel(figures['sb100-panels'])})",
        "",
        f"![Fig. 10 swarms]({rel(figures['fig10-swarms'])})",
        "",
        f"![Fig. 11]({rel(figures['fig11'])})",
        "",
        "Videos: `figures/fig7_n100.gif`, `figures/fig9_n100.gif`. Per-episode summaries: "
        "`figures/reproduction.json`.",
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(argv)


if __name__ == "__main__":
    sys.exit(run_main())
