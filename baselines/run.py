"""The film and score of one policy on one scenario: the parts of ``swarm-env run``.

``swarm-env run --policy SPEC`` runs one episode of a policy (default ``rules``, the
paper's rule controller) and writes, into one output folder: a video of the episode, the
paper's Fig. 8 plot (robots with k = 0…6 neighbours at d_u over time), the number of swarms
over time (raw, and smoothed by ``metrics.debounced_counts``) and a metrics summary
(``metrics.json``), and prints the summary and the folder it wrote. Every policy gets the
same files from the same code. In the video a policy that reports its behaviours (the
rules: ``behaviors`` and ``last_behavior``) has its robots coloured by behaviour, named in
a legend under the picture; any other policy's robots are drawn in one colour, under a
legend that names the policy.

The folder follows the rule of every ``swarm-env`` command (``swarm_env.clitools``):
``--out`` (default ``runs/run-SCENARIO-nN-seedS`` for the rules,
``runs/run-POLICY-SCENARIO-nN-seedS`` for another policy) if it is absent or empty, else the
next free ``_2``, ``_3`` ... beside it, unless ``--overwrite``.

The command itself is ``training.commands.run``: a policy spec may name a learned model, and
only the training layer knows how to load one. So the turn of a spec into a policy is passed in
(``PolicyResolver``) and this module, like all of ``baselines``, never imports ``training``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from baselines.commands import check_video_backend, env_params
from baselines.plots import plot_neighbor_counts, plot_series, smoothed_swarms_label
from swarm_env.clitools import (
    CommandError,
    Parser,
    add_output_arguments,
    add_robustness_arguments,
    check_targets,
    nonnegative_int,
    output_dir,
    positive_float,
    positive_int,
    robustness_kwargs,
)
from swarm_env.episode import EpisodeRecord, Policy, PolicyFactory, run_episode, write_json
from swarm_env.params import ACTIVATIONS, FRAMES
from swarm_env.scenarios import SCENARIOS

FILES = ("fig8_neighbors_at_du.png", "swarms.png", "metrics.json")
VIDEO_FPS_PER_STEP = 20  # frames per second x frame_every: plays at twice real time (dt 0.1 s)


class ResolvedPolicy(NamedTuple):
    """The policy a ``--policy`` spec names, ready for the run's one episode."""

    factory: PolicyFactory  # makes the policy (seeded for the episode) for an env
    name: str  # in the default folder name and the titles: "rules", "model-RUN", ...


PolicyResolver = Callable[[str, int], ResolvedPolicy]
"""``(spec, episode seed) -> ResolvedPolicy``; raises ``ValueError`` (a bad spec, a model
that cannot be loaded) or ``FileNotFoundError`` (a missing model file), naming the spec."""

RULES = "rules"  # the default policy, whose folder name carries no policy part


def run_parser() -> argparse.ArgumentParser:
    """The argument parser of ``swarm-env run`` (one-line errors, exit status 2)."""
    p = Parser(
        prog="swarm-env run",
        description="Run one policy (default: the paper's rule controller) on one scenario and "
        "write its video, figures and metrics into one folder: --out (default "
        "runs/run-SCENARIO-nN-seedS, or runs/run-POLICY-SCENARIO-nN-seedS for another policy) "
        "if it is absent or empty, else the next free --out_2, _3 ... beside it (--overwrite: "
        "write into --out as it is). Prints the summary and the folder.",
    )
    p.add_argument(
        "--policy",
        default=RULES,
        metavar="SPEC",
        help="rules (default), rules:READING (a named reading of baselines.READINGS, e.g. "
        "rules:hybrid), olfati-saber, reynolds, goal (the classical comparators, "
        "docs/comparators.md; olfati-saber:KEY=VALUE,... and reynolds:KEY=VALUE,... set "
        "their parameters), random, zero, or model:PATH for a saved SB3 model: its .zip or a "
        "training run folder holding model.zip (needs the train extra)",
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
    add_robustness_arguments(p)
    add_output_arguments(p, "runs/run-[POLICY-]SCENARIO-nN-seedS")
    p.add_argument("--video", default="gif", choices=["gif", "mp4", "none"])
    p.add_argument("--frame-every", type=positive_int, default=5, help="render every k-th step")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@dataclass(frozen=True)
class RunPlan:
    """A validated ``swarm-env run``: the policy, the episode to run and the folder to write."""

    policy: str  # the spec as given, e.g. "rules" or "model:runs/x"
    policy_name: str  # ResolvedPolicy.name
    factory: PolicyFactory
    env_kwargs: dict[str, Any]
    seed: int
    out: Path
    video: str
    frame_every: int  # 0: no video
    progress: bool


def plan_run(args: argparse.Namespace, resolve: PolicyResolver) -> RunPlan:
    """Check every input and the output folder, before any work; ``CommandError`` if bad.

    The policy is resolved and built once on an env of the run (not reset, so no episode
    starts), so that a missing model file, a missing train extra or a model trained for
    other observations is refused here, before the folder is chosen.
    """
    env_kwargs: dict[str, Any] = {
        "scenario": args.scenario,
        "n_robots": args.n_robots,
        "activation": args.activation,
        "frame": args.frame,
    }
    if args.sensing_radius is not None:
        env_kwargs["sensing_radius"] = args.sensing_radius
    env_kwargs.update(robustness_kwargs(args))
    if args.max_cycles is not None:
        env_kwargs["max_cycles"] = args.max_cycles
    env_params(env_kwargs)  # the env's own bounds (e.g. sensing_radius against d_u)
    check_video_backend(args.video)
    policy = resolve_checked(resolve, args.policy, args.seed, env_kwargs)
    tag = "" if policy.name == RULES else f"{policy.name}-"
    default = Path("runs") / f"run-{tag}{args.scenario}-n{args.n_robots}-seed{args.seed}"
    out = output_dir(args.out or default, overwrite=args.overwrite, what="--out")
    video_file = () if args.video == "none" else (f"episode.{args.video}",)
    check_targets(out, [*video_file, *FILES])
    return RunPlan(
        policy=args.policy,
        policy_name=policy.name,
        factory=policy.factory,
        env_kwargs=env_kwargs,
        seed=args.seed,
        out=out,
        video=args.video,
        frame_every=0 if args.video == "none" else args.frame_every,
        progress=not args.no_progress,
    )


def resolve_checked(
    resolve: PolicyResolver, spec: str, seed: int, env_kwargs: dict[str, Any]
) -> ResolvedPolicy:
    """``resolve(spec, seed)``, its policy built once on an env of ``env_kwargs`` (never
    reset); any fault of either is a ``CommandError``."""
    from swarm_env import flocking_v0

    try:
        policy = resolve(spec, seed)
        probe = flocking_v0.parallel_env(**env_kwargs)
        try:
            policy.factory(probe)
        finally:
            probe.close()
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None
    return policy


@dataclass
class RunResult:
    """The run's episode: its record, its frames and the behaviour names of its policy."""

    record: EpisodeRecord
    frames: list[np.ndarray]
    behaviors: tuple[str, ...]  # index = behaviour code; () for a policy that reports none


def run_policy(plan: RunPlan) -> RunResult:
    """The episode of the plan's policy; a value the env or the policy refuses is a
    ``CommandError``."""
    made: list[Policy] = []

    def factory(env: Any) -> Policy:
        made.append(plan.factory(env))
        return made[-1]

    try:
        rec, frames = run_episode(
            plan.env_kwargs,
            plan.seed,
            factory,
            frame_every=plan.frame_every,
            progress=plan.progress,
        )
    except ValueError as e:  # a policy that breaks the API mid-episode names itself
        raise CommandError(str(e)) from None
    behaviors = tuple(str(b) for b in getattr(made[0], "behaviors", ())) if made else ()
    return RunResult(rec, frames, behaviors)


def write_run(plan: RunPlan, result: RunResult) -> list[Path]:
    """Make the folder (only now: a failed run leaves none) and write the run's files."""
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    rec = result.record
    written = []
    if result.frames:
        from swarm_env.render import add_legend, legend_strip, palette_legend, save_video

        fps = max(1, round(VIDEO_FPS_PER_STEP / plan.frame_every))
        how = "   behaviour:" if result.behaviors else "   (one colour: it reports no behaviours)"
        title = f"policy: {plan.policy_name}{how}"
        strip = legend_strip(
            result.frames[0].shape[1], palette_legend(result.behaviors), title=title
        )
        framed = (add_legend(frame, strip) for frame in result.frames)
        written.append(save_video(framed, out / f"episode.{plan.video}", fps=fps))
    title = run_title(rec, plan.policy_name)
    written.append(plot_neighbor_counts([rec], out / "fig8_neighbors_at_du.png", title))
    written.append(
        plot_series(
            [rec],
            "n_components",
            "number of swarms",
            out / "swarms.png",
            title,
            smoothed="n_components_smoothed",
            smoothed_label=smoothed_swarms_label(rec.dt),
        )
    )
    doc = {
        "policy": plan.policy,
        "env": plan.env_kwargs,  # the env keywords of the run, robustness options included
        "behaviors": list(result.behaviors),  # the names of behavior_counts' columns
        "summary": rec.summary(),
        # The smoothed swarm count is a property, computed from n_components and t.
        "series": {**rec.__dict__, "n_components_smoothed": rec.n_components_smoothed},
    }
    written.append(write_json(out / "metrics.json", doc))
    return written


# A title longer than this (characters) no longer fits the figures' width on one line.
TITLE_WIDTH = 60


def run_title(rec: EpisodeRecord, policy: str | None = None) -> str:
    """The scenario, N, SB and the seed of a run, after ``policy`` (the figures' title); on
    two lines when one would run past ``TITLE_WIDTH`` (a model's name is long)."""
    where = f"{rec.scenario}, N = {rec.n_robots}, SB = {rec.sensing_radius:g} d_u, seed {rec.seed}"
    if not policy:
        return where
    joint = f"{policy}: {where}"
    return joint if len(joint) <= TITLE_WIDTH else f"{policy}\n{where}"


def print_summary(summary: dict[str, Any]) -> None:
    """The run's scalar results as a two-column table on stdout."""
    rows = [
        ("steps", summary["steps"]),
        ("mean neighbours at d_u (final)", f"{summary['final_mean_neighbors_at_du']:.2f}"),
        ("robots with k=0..6 at d_u (final)", summary["final_neighbor_histogram"]),
        ("Distance-Matrix error (final)", f"{summary['final_distance_matrix_error']:.4f}"),
        (
            "ψ6: within 1.2 d_u / six nearest / global (final)",
            " / ".join(
                f"{summary[k]:.2f}"
                for k in ("final_psi6_local", "final_psi6_six_nearest", "final_psi6_global")
            ),
        ),
        ("swarms: final / max", f"{summary['final_n_components']} / {summary['max_n_components']}"),
        ("swarms, smoothed: final", summary["final_n_components_smoothed"]),
        ("split / merge events, lasting", f"{summary['splits']} / {summary['merges']}"),
        ("split / merge events, raw", f"{summary['raw_splits']} / {summary['raw_merges']}"),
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


def run_command(argv: Sequence[str] | None, resolve: PolicyResolver) -> int:
    """``swarm-env run`` with ``resolve`` turning ``--policy`` into a policy: plan (all
    checks), run the episode, write, print."""
    plan = plan_run(run_parser().parse_args(argv), resolve)
    result = run_policy(plan)
    written = write_run(plan, result)
    who = "Lee-Chong rule policy" if plan.policy == RULES else f"policy {plan.policy}"
    print(f"\n{who}: {run_title(result.record)}")
    print_summary(result.record.summary())
    print(f"\nwrote {plan.out}/: " + ", ".join(p.name for p in written))
    return 0
