"""``swarm-env run``: the rule policy on one scenario, with its video, figures and metrics.

It writes, into one output folder: a video of the episode (robots coloured by the
behaviour they ran), the paper's Fig. 8 plot (robots with k = 0…6 neighbours at d_u over
time), the number of swarms over time and a metrics summary (``metrics.json``), and prints
the summary and the folder it wrote. The folder follows the rule of every ``swarm-env``
command (``swarm_env.clitools``): ``--out`` (default ``runs/run-SCENARIO-nN-seedS``) if it
is absent or empty, else the next free ``_2``, ``_3`` ... beside it, unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.commands import check_video_backend, env_params
from baselines.lee_chong import LeeChongPolicy
from baselines.plots import plot_neighbor_counts, plot_series
from swarm_env.clitools import (
    CommandError,
    Parser,
    add_output_arguments,
    check_targets,
    nonnegative_int,
    output_dir,
    positive_float,
    positive_int,
)
from swarm_env.episode import EpisodeRecord, run_episode, write_json
from swarm_env.params import ACTIVATIONS, FRAMES
from swarm_env.scenarios import SCENARIOS

FILES = ("fig8_neighbors_at_du.png", "swarms.png", "metrics.json")
VIDEO_FPS_PER_STEP = 20  # frames per second x frame_every: plays at twice real time (dt 0.1 s)


def run_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="swarm-env run",
        description="Run the paper's rule controller on one scenario and write its video, "
        "figures and metrics into one folder: --out (default runs/run-SCENARIO-nN-seedS) if "
        "it is absent or empty, else the next free --out_2, _3 ... beside it (--overwrite: "
        "write into --out as it is). Prints the summary and the folder.",
    )
    p.add_argument("--scenario", default="fig7", choices=sorted(SCENARIOS))
    p.add_argument("--n-robots", type=positive_int, default=100)
    p.add_argument(
        "--sensing-radius", type=positive_float, default=None, help="SB (default 3.5 d_u)"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--max-cycles", type=positive_int, default=None, help="steps (default 1000)")
    p.add_argument("--activation", default="synchronous", choices=ACTIVATIONS)
    p.add_argument("--frame", default="goal", choices=FRAMES)
    add_output_arguments(p, "runs/run-SCENARIO-nN-seedS")
    p.add_argument("--video", default="gif", choices=["gif", "mp4", "none"])
    p.add_argument("--frame-every", type=positive_int, default=5, help="render every k-th step")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@dataclass(frozen=True)
class RunPlan:
    """A validated ``swarm-env run``: the episode to run and the folder to write."""

    env_kwargs: dict[str, Any]
    seed: int
    out: Path
    video: str
    frame_every: int  # 0: no video
    progress: bool


def plan_run(args: argparse.Namespace) -> RunPlan:
    """Check every input and the output folder, before any work; ``CommandError`` if bad."""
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
    env_params(env_kwargs)  # the env's own bounds (e.g. sensing_radius against d_u)
    check_video_backend(args.video)
    default = Path("runs") / f"run-{args.scenario}-n{args.n_robots}-seed{args.seed}"
    out = output_dir(args.out or default, overwrite=args.overwrite, what="--out")
    video_file = () if args.video == "none" else (f"episode.{args.video}",)
    check_targets(out, [*video_file, *FILES])
    return RunPlan(
        env_kwargs=env_kwargs,
        seed=args.seed,
        out=out,
        video=args.video,
        frame_every=0 if args.video == "none" else args.frame_every,
        progress=not args.no_progress,
    )


def run_rules(plan: RunPlan) -> tuple[EpisodeRecord, list[np.ndarray]]:
    """The episode of ``LeeChongPolicy``; a value the env refuses is a ``CommandError``."""
    try:
        return run_episode(
            plan.env_kwargs,
            plan.seed,
            LeeChongPolicy,
            frame_every=plan.frame_every,
            progress=plan.progress,
        )
    except ValueError as e:
        raise CommandError(str(e)) from None


def write_run(plan: RunPlan, rec: EpisodeRecord, frames: Sequence[np.ndarray]) -> list[Path]:
    """Make the folder (only now: a failed run leaves none) and write the run's files."""
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if frames:
        from swarm_env.render import save_video

        fps = max(1, round(VIDEO_FPS_PER_STEP / plan.frame_every))
        written.append(save_video(frames, out / f"episode.{plan.video}", fps=fps))
    title = run_title(rec)
    written.append(plot_neighbor_counts([rec], out / "fig8_neighbors_at_du.png", title))
    written.append(
        plot_series([rec], "n_components", "number of swarms", out / "swarms.png", title)
    )
    doc = {"summary": rec.summary(), "series": rec.__dict__}
    written.append(write_json(out / "metrics.json", doc))
    return written


def run_title(rec: EpisodeRecord) -> str:
    return f"{rec.scenario}, N = {rec.n_robots}, SB = {rec.sensing_radius:g} d_u, seed {rec.seed}"


def print_summary(summary: dict[str, Any]) -> None:
    """The run's scalar results as a two-column table on stdout."""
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


def run_main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env run``: plan (all checks), run the episode, write, print."""
    plan = plan_run(run_parser().parse_args(argv))
    rec, frames = run_rules(plan)
    written = write_run(plan, rec, frames)
    print(f"\nLee-Chong rule policy: {run_title(rec)}")
    print_summary(rec.summary())
    print(f"\nwrote {plan.out}/: " + ", ".join(p.name for p in written))
    return 0
