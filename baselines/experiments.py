"""The main job (``swarm-env run``) and the paper's experiments (``swarm-env reproduce``).

``swarm-env run`` runs the rule policy on one scenario and writes, into an output folder it
names: a video of the episode, the paper's Fig. 8 plot (robots with k = 0…6 neighbours at
d_u over time), the number of swarms over time, and a metrics summary (JSON, and a short
table on the terminal).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import metrics as M
from swarm_env.scenarios import SCENARIOS


@dataclass
class EpisodeRecord:
    """Time series of one episode, one entry per recorded step (t = 0 is the reset)."""

    scenario: str
    n_robots: int
    sensing_radius: float
    seed: int
    dt: float
    t: list[int] = field(default_factory=list)
    neighbor_histogram: list[list[int]] = field(default_factory=list)
    mean_neighbors_at_du: list[float] = field(default_factory=list)
    n_components: list[int] = field(default_factory=list)
    distance_matrix_error: list[float] = field(default_factory=list)
    goal_progress: list[float] = field(default_factory=list)
    arrival_fraction: list[float] = field(default_factory=list)
    min_pair_distance: list[float] = field(default_factory=list)
    min_obstacle_clearance: list[float] = field(default_factory=list)
    obstacle_contacts: list[int] = field(default_factory=list)
    behavior_counts: list[list[int]] = field(default_factory=list)
    episode_reward: float = 0.0
    inside_obstacle: int = 0

    def append(self, metrics: dict[str, Any], behavior_counts: Sequence[int]) -> None:
        self.t.append(int(metrics["t"]))
        self.neighbor_histogram.append([int(v) for v in metrics["neighbor_histogram"]])
        for key in (
            "mean_neighbors_at_du",
            "distance_matrix_error",
            "goal_progress",
            "arrival_fraction",
            "min_pair_distance",
            "min_obstacle_clearance",
        ):
            getattr(self, key).append(float(metrics[key]))
        self.n_components.append(int(metrics["n_components"]))
        self.obstacle_contacts.append(int(metrics["obstacle_contacts"]))
        self.behavior_counts.append([int(v) for v in behavior_counts])

    def summary(self) -> dict[str, Any]:
        """Scalar results of the episode."""
        splits, merges = M.split_merge_events(self.n_components)
        arrival = np.asarray(self.arrival_fraction)
        reached = np.flatnonzero(arrival >= 0.9)
        final_hist = self.neighbor_histogram[-1]
        return {
            "scenario": self.scenario,
            "n_robots": self.n_robots,
            "sensing_radius": self.sensing_radius,
            "seed": self.seed,
            "steps": self.t[-1],
            "episode_reward_per_robot": self.episode_reward / self.n_robots,
            "final_mean_neighbors_at_du": self.mean_neighbors_at_du[-1],
            "final_neighbor_histogram": final_hist,
            "final_distance_matrix_error": self.distance_matrix_error[-1],
            "final_n_components": self.n_components[-1],
            "max_n_components": max(self.n_components),
            "splits": splits,
            "merges": merges,
            "obstacle_contacts": self.obstacle_contacts[-1],
            "robot_steps_inside_obstacle": self.inside_obstacle,
            "min_pair_distance": float(np.min(self.min_pair_distance)),
            "min_obstacle_clearance": float(np.min(self.min_obstacle_clearance)),
            "final_goal_progress": self.goal_progress[-1],
            "final_arrival_fraction": self.arrival_fraction[-1],
            "time_to_90pct_arrival_s": (
                float(self.t[reached[0]] * self.dt) if len(reached) else None
            ),
        }


def run_episode(
    env_kwargs: dict[str, Any],
    seed: int,
    policy_factory: Callable[[Any], Any] | None = None,
    record_every: int = 1,
    frame_every: int = 0,
    progress: bool = False,
    positions: np.ndarray | None = None,
) -> tuple[EpisodeRecord, list[np.ndarray]]:
    """Run one episode of the rule policy (or ``policy_factory(env)``) and record metrics.

    Uses only the PettingZoo API for acting; the true positions are read for the metrics.
    Frames are rendered every ``frame_every`` steps (0: none).
    """
    from baselines import BEHAVIORS, LeeChongPolicy
    from swarm_env import flocking_v0

    kwargs = dict(env_kwargs)
    if frame_every:
        kwargs["render_mode"] = "rgb_array"
    env = flocking_v0.parallel_env(**kwargs)
    policy = (policy_factory or LeeChongPolicy)(env)
    options = {"positions": positions} if positions is not None else None
    obs, _ = env.reset(seed=seed, options=options)
    raw = env.unwrapped
    p = raw.params
    scenario_name = p.scenario.name
    rec = EpisodeRecord(scenario_name, p.n_robots, p.sensing_radius, seed, p.dt)
    n_behaviors = len(BEHAVIORS)
    rec.append(raw.metrics(), [0] * n_behaviors)
    frames: list[np.ndarray] = []
    if frame_every:
        frames.append(raw.render())
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=p.max_cycles, desc=f"{scenario_name} N={p.n_robots}", unit="step")
    while env.agents:
        actions = policy(obs)
        obs, rewards, _, _, _ = env.step(actions)
        rec.episode_reward += float(sum(rewards.values()))
        rec.inside_obstacle += int(raw.world.field.contains(raw.world.positions).sum())
        behavior = getattr(policy, "last_behavior", None)
        counts = (
            np.bincount(np.asarray(behavior), minlength=n_behaviors).tolist()
            if behavior is not None
            else [0] * n_behaviors
        )
        if raw.t % record_every == 0 or not env.agents:
            rec.append(raw.metrics(), counts)
        if frame_every and (raw.t % frame_every == 0 or not env.agents):
            colors = np.asarray(behavior) if behavior is not None else None
            caption = f"{scenario_name}  t = {raw.t * p.dt:5.1f} s   swarms: {rec.n_components[-1]}"
            frames.append(render_with(raw, colors, caption))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    env.close()
    return rec, frames


def render_with(raw: Any, colors: np.ndarray | None, caption: str) -> np.ndarray:
    from swarm_env.render import render_frame

    return render_frame(raw.render_spec(colors=colors, caption=caption))


# ---- plots ---------------------------------------------------------------------------------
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
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
        ("time to 90% arrival (s)", summary["time_to_90pct_arrival_s"]),
        ("episode reward per robot", f"{summary['episode_reward_per_robot']:.1f}"),
    ]
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


def to_jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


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
            env_kwargs, args.seed, frame_every=frame_every, progress=not args.no_progress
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


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(argv)


if __name__ == "__main__":
    sys.exit(run_main())
