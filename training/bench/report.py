"""The report of ``swarm-env bench``: markdown tables, the ratios, the scaling plot.

Made from the measurement rows alone (the lines of ``bench.jsonl``), one table per kind of
measurement; rows that failed are listed at the end and counted at the top, so a report
with failures is never mistaken for a complete one.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from swarm_env.render import save_figure

Row = dict[str, Any]


def failed(row: Row) -> bool:
    """A configuration that was not measured: it failed, or its peer is not installed."""
    return "error" in row or "skipped" in row


def ppo_setting(row: Row) -> str:
    """The PPO hyper-parameters of a row, as the table heading states them."""
    n_steps, batch = row.get("n_steps", 2048), row.get("batch_size", 64)
    if (n_steps, batch) == (2048, 64):
        return "SB3 defaults: n_steps 2048 per sub-env, batch 64, 10 epochs"
    return f"SB3 defaults but n_steps {n_steps} per sub-env and batch {batch}; 10 epochs"


def fmt_rate(x: float) -> str:
    """A rate in a table: thousands separated, two decimals below 100."""
    return f"{x:,.0f}" if x >= 100 else f"{x:,.2f}"


def md_section(
    title: str, header: Sequence[str], lines: Sequence[str], note: str | None = None
) -> list[str]:
    """A "### title" heading, an optional note, and a table of ``lines`` under ``header``."""
    out = [f"### {title}", ""]
    if note:
        out += [note, ""]
    return [*out, "| " + " | ".join(header) + " |", "|" + "---|" * len(header), *lines, ""]


def step_section(rows: Sequence[Row]) -> list[str]:
    """``step()`` throughput, one line per (scenario, actions, N)."""
    return md_section(
        "`step()` throughput (PettingZoo API, one env)",
        [
            "scenario",
            "actions",
            "N",
            "ms/step",
            "env-steps/s",
            "robot-steps/s",
            "µs per robot-step",
            "peak RSS (MB)",
        ],
        [
            f"| {r['scenario']} | {r['policy']} | {r['n_robots']:,} | {r['ms_per_step']:.3f} "
            f"| {fmt_rate(r['env_steps_per_s'])} | {fmt_rate(r['robot_steps_per_s'])} | "
            f"{1e3 * r['ms_per_step'] / r['n_robots']:.2f} | {r['peak_rss_mb']:.0f} |"
            for r in rows
        ],
    )


def split_section(rows: Sequence[Row]) -> list[str]:
    """Where a step's time goes, part by part."""
    return md_section(
        "Where a step's time goes (ms; random actions)",
        [
            "scenario",
            "N",
            "sensing",
            "dynamics",
            "reward",
            "PettingZoo adapter: checks, dicts, infos",
            "other",
            "step total",
            "metrics() (not in step)",
        ],
        [
            f"| {r['scenario']} | {r['n_robots']:,} | {r['sensing_ms']:.3f} | "
            f"{r['dynamics_ms']:.3f} | {r['reward_ms']:.3f} | {r['adapter_ms']:.3f} | "
            f"{r['other_ms']:.3f} | {r['step_ms']:.3f} | {r['metrics_ms']:.3f} |"
            for r in rows
        ],
        note="Each part timed alone on one state; `step()` timed as the env evolves; 'other'"
        " is the step minus the parts (glue, and the state moving on; can be negative).",
    )


def policy_section(rows: Sequence[Row]) -> list[str]:
    """The rule policy's own cost per call."""
    return md_section(
        "The rule policy's own cost (`LeeChongPolicy.act` on one batch)",
        ["scenario", "N", "ms per act"],
        [f"| {r['scenario']} | {r['n_robots']:,} | {r['ms_per_act']:.3f} |" for r in rows],
    )


ROUTE_NAMES = {"native": "FlockingVecEnv", "supersuit": "SuperSuit (tutorial route)"}


def vecenv_section(rows: Sequence[Row]) -> list[str]:
    """SB3 VecEnv collection, one line per (route, world count)."""
    return md_section(
        "SB3 VecEnv collection (random actions, fig7)",
        ["route", "worlds", "robots each", "SB3 envs", "ms/step", "robot-steps/s"],
        [
            f"| {ROUTE_NAMES[r.get('route', 'native')]} | {r['n_worlds']} | {r['n_robots']} | "
            f"{r['num_envs']} | {r['ms_per_step']:.3f} | {fmt_rate(r['robot_steps_per_s'])} |"
            for r in rows
        ],
    )


def ppo_section(rows: Sequence[Row]) -> list[str]:
    """PPO ``learn()``, ours and the peer's, split into rollout, env and gradient phase."""
    med = statistics.median
    lines = []
    for r in rows:
        name = "swarm_env FlockingVecEnv" if r["bench"] == "ppo" else r.get("what", "peer")
        env_s = f"{med(r['env_s']):.2f}" if r.get("env_s") else "–"
        grad = med(w - x for w, x in zip(r["wall_s"], r["rollout_s"], strict=True))
        lines.append(
            f"| {name} | {r['n_robots']} | {r['sb3_timesteps']:,} | {med(r['wall_s']):.2f} "
            f"| {med(r['rollout_s']):.2f} | {env_s} | {grad:.2f} | "
            f"{fmt_rate(r['timesteps_per_s'])} | {fmt_rate(r['rollout_timesteps_per_s'])} |"
        )
    return md_section(
        f"PPO `learn()` ({ppo_setting(rows[0])}; 1 torch thread)",
        [
            "what",
            "N",
            "timesteps",
            "wall (s)",
            "rollout (s)",
            "env in rollout (s)",
            "rest: gradient phase (s)",
            "timesteps/s",
            "rollout only: timesteps/s",
        ],
        lines,
        note="Medians over the runs; the rollout is split into the VecEnv's `step_wait` and"
        " SB3's own per-step work, and the rest of `learn()` is the gradient phase.",
    )


def peers_section(rows: Sequence[Row]) -> list[str]:
    """The peers' ``step()`` throughput, measured in the same run."""
    return md_section(
        "Peers, same run (random actions, one env)",
        ["peer", "N", "ms/step", "env-steps/s", "robot-steps/s"],
        [
            f"| {r['peer']} {r.get('version', '')} | {r['n_robots']} | {r['ms_per_step']:.2f} "
            f"| {fmt_rate(r['env_steps_per_s'])} | {fmt_rate(r['robot_steps_per_s'])} |"
            for r in rows
        ],
    )


ADAPTER_NAMES = {
    "vecenv": "SB3 FlockingVecEnv (raw)",
    "torchrl": "TorchRL FlockingTorchRLEnv (batched)",
    "pettingzoo": "PettingZoo dicts (one world)",
}


def adapter_section(rows: Sequence[Row]) -> list[str]:
    """The adapters side by side per shape, then RLlib's sampling per env-runner count."""
    lines = [
        f"| {ADAPTER_NAMES[r['adapter']]} | {r['n_worlds']} | {r['n_robots']} | "
        f"{r['ms_per_step']:.3f} | {fmt_rate(r['robot_steps_per_s'])} |"
        for r in rows
        if r["adapter"] != "rllib"
    ]
    out = (
        md_section(
            "Adapters (random actions, fig7; a world resets after 200 steps)",
            ["adapter", "worlds", "robots each", "ms/step", "robot-steps/s"],
            lines,
        )
        if lines
        else []
    )
    rllib = [r for r in rows if r["adapter"] == "rllib"]
    if rllib:
        out += md_section(
            "RLlib env runners (PPO sampling through ParallelPettingZooEnv, fig7)",
            ["env runners", "robots per world", "env-steps/s", "robot-steps/s"],
            [
                f"| {r['num_env_runners']} | {r['n_robots']} | {fmt_rate(r['env_steps_per_s'])} "
                f"| {fmt_rate(r['robot_steps_per_s'])} |"
                for r in rllib
            ],
            note=rllib[0].get("method"),
        )
    return out


SECTIONS: tuple[tuple[Callable[[Row], bool], Callable[[Sequence[Row]], list[str]]], ...] = (
    (lambda r: r.get("bench") == "env_step", step_section),
    (lambda r: r.get("bench") == "split", split_section),
    (lambda r: r.get("bench") == "policy", policy_section),
    (lambda r: r.get("bench") == "vecenv", vecenv_section),
    (lambda r: r.get("bench") in ("ppo", "peer_ppo"), ppo_section),
    (lambda r: r.get("bench") == "peer" and "env_steps_per_s" in r, peers_section),
    (lambda r: r.get("bench") == "adapter", adapter_section),
)
"""Each table of the report: which measured rows it shows, and how."""


def header_lines(meta: Row, command: str) -> list[str]:
    """The command, the machine and the method, above the tables."""
    return [
        f"Command: `{command}`  ",
        f"Machine: {meta['machine']}, {meta['cores']} cores, "
        f"Python {meta['python']}, numpy {meta['numpy']}; medians of {meta['repeats']} "
        f"repeats of ~{meta['target_s']} s after a warm-up.",
        "",
    ]


def failure_lines(rows: Sequence[Row]) -> list[str]:
    """One line per configuration that was not measured, and why."""
    return [
        f"- not measured: {r.get('spec', r)}: {r.get('error', r.get('skipped'))}"
        for r in rows
        if failed(r)
    ]


def markdown_report(
    rows: list[Row],
    meta: Row,
    command: str,
    n_configs: int | None = None,
) -> str:
    """The tables, as printed to the terminal and pasted into docs/performance.md.

    ``n_configs`` is how many configurations were run (default: the rows); if any was not
    measured, the report says how many at the top and lists them, with why, at the end.
    """
    errors = [r for r in rows if failed(r)]
    measured = [r for r in rows if not failed(r)]
    n_configs = len(rows) if n_configs is None else n_configs
    out = header_lines(meta, command)
    if errors:
        out += [f"**Incomplete: {len(errors)} of {n_configs} configurations not measured**", ""]
    for shows, section in SECTIONS:
        chosen = [r for r in measured if shows(r)]
        if chosen:
            out += section(chosen)
    out += ratio_lines(measured)
    out += failure_lines(rows)
    return "\n".join(out) + "\n"


def ratio_lines(rows: list[Row]) -> list[str]:
    """The speed goals as ratios of figures measured in this one run."""

    def find(**kw: Any) -> Row | None:
        for r in rows:
            if all(r.get(k) == v for k, v in kw.items()) and not failed(r):
                return r
        return None

    lines: list[str] = []
    ours = find(bench="env_step", scenario="fig7", policy="rules", n_robots=100)
    for peer in ("vmas_flocking", "mpe2_simple_spread"):
        other = find(bench="peer", peer=peer, n_robots=100)
        if ours and other and "env_steps_per_s" in other:
            ratio = ours["env_steps_per_s"] / other["env_steps_per_s"]
            lines.append(
                f"- fig7, 100 robots, rule policy in the loop vs {peer} at 100 agents: "
                f"**{ratio:,.0f}×** env-steps/s"
            )
    lines += ppo_ratio_lines(find(bench="ppo"), find(bench="peer_ppo"))
    for w in sorted({r["n_worlds"] for r in rows if r.get("bench") == "vecenv" and not failed(r)}):
        native = find(bench="vecenv", route="native", n_worlds=w)
        tutorial = find(bench="vecenv", route="supersuit", n_worlds=w)
        if native and tutorial:
            lines.append(
                f"- VecEnv collection, {w} × {native['n_robots']} robots: FlockingVecEnv "
                f"**{native['robot_steps_per_s'] / tutorial['robot_steps_per_s']:.2f}×** the "
                "SuperSuit route over the same env"
            )
    shapes = {(r["n_worlds"], r["n_robots"]) for r in rows if r.get("adapter") == "torchrl"}
    for w, n in sorted(shapes):
        raw = find(bench="adapter", adapter="vecenv", n_worlds=w, n_robots=n)
        batched = find(bench="adapter", adapter="torchrl", n_worlds=w, n_robots=n)
        if raw and batched:
            lines.append(
                f"- Adapters, {w} × {n} robots: the batched TorchRL env "
                f"**{batched['robot_steps_per_s'] / raw['robot_steps_per_s']:.2f}×** the raw "
                "FlockingVecEnv's robot-steps/s"
            )
    return ["### Ratios (this run)", "", *lines, ""] if lines else []


def ppo_ratio_lines(a: Row | None, b: Row | None) -> list[str]:
    """Our PPO ``learn()`` rate over the peer's, if both ran with the same settings."""
    if not (a and b):
        return []
    if any(a.get(k) != b.get(k) for k in ("n_steps", "batch_size")):
        return ["- PPO learn(): not compared, the two ran with different hyper-parameters"]
    pairs = a.get("pair_ratios")
    each = f"; each pair run back to back: {', '.join(f'{x:.2f}' for x in pairs)}" if pairs else ""
    return [
        f"- PPO learn(): **{a['timesteps_per_s'] / b['timesteps_per_s']:.2f}×** "
        "SuperSuit + MPE2 at the same robot count and hyper-parameters (medians"
        f"{each}; rollout collection alone: "
        f"{a['rollout_timesteps_per_s'] / b['rollout_timesteps_per_s']:.2f}×)"
    ]


def plot_scaling(rows: list[Row], path: Path) -> Path:
    """Cost per robot-step against N (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    steps = [r for r in rows if r.get("bench") == "env_step" and not failed(r)]
    for scen in sorted({r["scenario"] for r in steps}):
        for pol in sorted({r["policy"] for r in steps}):
            sel = sorted(
                (r for r in steps if r["scenario"] == scen and r["policy"] == pol),
                key=lambda r: r["n_robots"],
            )
            if sel:
                ns = [r["n_robots"] for r in sel]
                us = [1e3 * r["ms_per_step"] / r["n_robots"] for r in sel]
                ax.plot(ns, us, marker="o", label=f"{scen}, {pol}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("robots N")
    ax.set_ylabel("µs per robot-step")
    ax.set_title("swarm_env: cost per robot-step vs N")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save_figure(fig, path)
