"""``swarm-env bench``: how fast the env steps, measured as medians of timed repeats.

Each configuration gets a warm-up, then ``--repeats`` timed repeats of about ``--target-s``
seconds; the table reports the median. The machine is shared and noisy: compare ratios
measured in one run, never figures from different runs. Each configuration runs in a fresh
subprocess (``training.bench.measure``) so its peak resident memory (RSS) is its own.

Every argument is checked before the first measurement (one line, exit status 2). A
configuration that fails while running is kept as a row with its error, the report says how
many were not measured, and the exit status is 1: a run is green only if every
configuration was measured."""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import shutil
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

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
from training.bench.measure import ADAPTERS, in_subprocess
from training.bench.report import failed, markdown_report, plot_scaling

OUTPUT_FILES = ("bench.jsonl", "bench.md", "scaling.png")
"""What a run writes into ``--out`` (checked before any measurement)."""
PARTS = ("step", "split", "policy", "vecenv", "ppo", "peers", "adapters")


def merge_ppo_repeats(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per PPO measurement ("ppo" ours, "peer_ppo" the peer's) out of the one-repeat
    rows ``main`` runs in turn: their wall and rollout times pooled, rates from the medians,
    and ``pair_ratios``, the peer's wall time over ours for each pair run back to back."""
    out = [r for r in rows if r.get("bench") not in ("ppo", "peer_ppo") or "error" in r]
    merged: dict[str, dict[str, Any]] = {}
    for kind in ("ppo", "peer_ppo"):
        runs = [r for r in rows if r.get("bench") == kind and "error" not in r]
        if not runs:
            continue
        walls = [w for r in runs for w in r["wall_s"]]
        rollouts = [x for r in runs for x in r["rollout_s"]]
        envs = [x for r in runs for x in r.get("env_s", [])]
        ts = runs[0]["sb3_timesteps"]
        if any(r["sb3_timesteps"] != ts for r in runs):
            raise ValueError(f"{kind} runs disagree on their timestep count")
        merged[kind] = {
            **runs[0],
            "wall_s": walls,
            "rollout_s": rollouts,
            "env_s": envs,
            "timesteps_per_s": round(ts / statistics.median(walls), 1),
            "rollout_timesteps_per_s": round(ts / statistics.median(rollouts), 1),
            "merged_from": len(runs),
        }
    if "ppo" in merged and "peer_ppo" in merged:
        ours, peer = merged["ppo"], merged["peer_ppo"]
        same = ("sb3_timesteps", "n_steps", "batch_size")
        if all(ours.get(k) == peer.get(k) for k in same):
            ours["pair_ratios"] = [
                round(p / o, 3) for o, p in zip(ours["wall_s"], peer["wall_s"], strict=False)
            ]
    return out + list(merged.values())


def _batch_size(text: str) -> int:
    """An argparse type: a PPO minibatch size, an int >= 2 (SB3 refuses 1)."""
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not an int >= 2")
    return value


def _shape(text: str) -> tuple[int, int]:
    """``WxN`` as (worlds, robots each), both ints >= 1."""
    worlds, sep, robots = text.lower().partition("x")
    try:
        shape = (int(worlds), int(robots))
    except ValueError:
        shape = (0, 0)
    if not sep or min(shape) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not WxN with ints >= 1 (e.g. 16x20)")
    return shape


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``swarm-env bench`` (one-line errors, exit status 2)."""
    p = Parser(prog="swarm-env bench", description=__doc__)
    p.add_argument("--n", type=positive_int, nargs="+", default=[10, 100, 1000, 10000])
    p.add_argument("--scenarios", nargs="+", default=["open", "fig7"])
    p.add_argument(
        "--policies", nargs="+", default=["random", "rules"], choices=["random", "rules"]
    )
    p.add_argument("--repeats", type=positive_int, default=3)
    p.add_argument("--target-s", type=positive_float, default=1.0, help="seconds per repeat")
    p.add_argument(
        "--worlds",
        type=positive_int,
        nargs="*",
        default=[1, 4, 16],
        help="VecEnv world counts (20 robots each); none to skip",
    )
    p.add_argument(
        "--routes",
        nargs="+",
        default=["native", "supersuit"],
        choices=["native", "supersuit"],
        help="VecEnv routes to time: ours, and the PettingZoo tutorial route via SuperSuit",
    )
    p.add_argument(
        "--adapter-shapes",
        type=_shape,
        nargs="*",
        default=[(16, 20), (4, 100)],
        metavar="WxN",
        help="worlds x robots each for the adapters part (default: 16x20 4x100); none to skip",
    )
    p.add_argument(
        "--adapters",
        nargs="+",
        default=list(ADAPTERS),
        choices=list(ADAPTERS),
        help="adapters to time (default: all; torchrl and rllib need their extras)",
    )
    p.add_argument(
        "--rllib-runners",
        type=positive_int,
        nargs="*",
        default=[1, 2],
        help="RLlib env-runner counts to time (20 robots per world); none to skip",
    )
    p.add_argument("--ppo-timesteps", type=nonnegative_int, default=20000, help="0 skips PPO")
    p.add_argument(
        "--ppo-n-steps", type=positive_int, default=2048, help="PPO n_steps per sub-env (SB3's)"
    )
    p.add_argument("--ppo-batch-size", type=_batch_size, default=64, help="PPO batch (SB3's)")
    p.add_argument("--peers", action="store_true", help="time VMAS and MPE2 in this run too")
    p.add_argument(
        "--peers-python",
        default=None,
        help="interpreter with vmas and mpe2 installed (default: this one)",
    )
    p.add_argument("--peer-n", type=positive_int, nargs="+", default=[10, 100])
    p.add_argument(
        "--only",
        nargs="+",
        default=[part for part in PARTS if part != "adapters"],
        choices=list(PARTS),
        help="measure only these parts (default: all but 'adapters', which needs the rllib and "
        "torchrl extras; 'peers' also needs --peers)",
    )
    add_output_arguments(p, "bench")
    return p


def check_args(args: argparse.Namespace) -> None:
    """Check what the parser cannot: scenarios and robot counts the env accepts, and the
    peers' interpreter; ``CommandError`` (one line) naming the first bad input."""
    from swarm_env.params import FlockingParams
    from swarm_env.scenarios import scenario_name

    try:
        for scenario in args.scenarios:
            scenario_name(scenario, "--scenarios")
    except ValueError as e:
        raise CommandError(str(e)) from None
    wants_env = {"step", "split", "policy"} & set(args.only)
    for n in args.n if wants_env else ():
        for scenario in args.scenarios:
            try:
                FlockingParams.from_kwargs(n_robots=n, scenario=scenario)
            except ValueError as e:  # e.g. more robots than memory allows
                raise CommandError(f"--n {n}: {e}") from None
    if "adapters" in args.only:
        wanted = set(args.adapters) & {"torchrl", "rllib"}
        if not args.adapter_shapes:
            wanted.discard("torchrl")
        if not args.rllib_runners:
            wanted.discard("rllib")
        for adapter, module in (("torchrl", "torchrl"), ("rllib", "ray")):
            if adapter in wanted and importlib.util.find_spec(module) is None:
                raise CommandError(
                    f"--adapters {adapter}: {module} is not installed "
                    f'(pip install -e ".[{adapter}]")'
                )
    if args.peers_python is not None and shutil.which(args.peers_python) is None:
        raise CommandError(f"--peers-python {args.peers_python!r}: no such executable")


def env_specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The single-env configurations: ``step()``, its split, the rule policy's own cost."""
    t, r, parts = args.target_s, args.repeats, set(args.only)
    specs: list[dict[str, Any]] = []
    for scen in args.scenarios:
        if "step" in parts:
            specs += [
                dict(kind="env_step", n_robots=n, scenario=scen, policy=pol, target_s=t, repeats=r)
                for pol in args.policies
                for n in args.n
            ]
        for kind in ("split", "policy"):
            if kind in parts:
                specs += [
                    dict(kind=kind, n_robots=n, scenario=scen, target_s=t, repeats=r)
                    for n in args.n
                ]
    return specs


def vecenv_specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The SB3 VecEnv configurations, per route and world count."""
    if "vecenv" not in args.only:
        return []
    return [
        dict(kind="vecenv", n_worlds=w, n_robots=20, target_s=args.target_s, repeats=args.repeats)
        | {"route": route}
        for route in args.routes
        for w in args.worlds
    ]


def peer_specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The peers' ``step()`` configurations (with ``--peers`` only)."""
    if "peers" not in args.only or not args.peers:
        return []
    return [
        dict(kind="peer", peer=peer, n=n, target_s=max(args.target_s, 1.5), repeats=args.repeats)
        for peer in ("vmas_flocking", "mpe2_simple_spread")
        for n in args.peer_n
    ]


def ppo_specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """PPO ``learn()`` runs, one per subprocess, ours and the peer's in turn.

    Alternating them means a slow spell of the shared machine hits both alike;
    ``merge_ppo_repeats`` gathers them afterwards.
    """
    if "ppo" not in args.only or not args.ppo_timesteps:
        return []
    hyper = dict(n_steps=args.ppo_n_steps, batch_size=args.ppo_batch_size)
    ours = dict(kind="ppo", n_robots=10, total_timesteps=args.ppo_timesteps, repeats=1, **hyper)
    peer = dict(
        kind="peer", peer="sb3_supersuit_mpe2", n=10, timesteps=args.ppo_timesteps, repeats=1
    )
    pair = [ours, peer | hyper] if args.peers else [ours]
    return [spec for _ in range(args.repeats) for spec in pair]


def adapter_specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The adapters' configurations: each shape's adapters back to back (so a slow spell
    of the shared machine hits them alike), then RLlib per env-runner count."""
    if "adapters" not in args.only:
        return []
    t, r = args.target_s, args.repeats
    specs = [
        dict(kind="adapter", adapter=a, n_worlds=w, n_robots=n, target_s=t, repeats=r)
        for w, n in args.adapter_shapes
        for a in args.adapters
        if a != "rllib"
    ]
    if "rllib" in args.adapters:
        specs += [
            dict(
                kind="adapter",
                adapter="rllib",
                n_worlds=k,
                n_robots=20,
                target_s=t,
                repeats=r,
                num_env_runners=k,
            )
            for k in args.rllib_runners
        ]
    return specs


def plan_specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every configuration to measure, in run order; ``CommandError`` if there is none."""
    specs = env_specs(args) + vecenv_specs(args) + peer_specs(args) + ppo_specs(args)
    specs += adapter_specs(args)
    if not specs:
        raise CommandError(
            f"nothing to measure: --only {' '.join(args.only)} selects no configuration "
            "(empty --worlds, --ppo-timesteps 0, 'peers' without --peers, or 'adapters' with "
            "no --adapter-shapes and no --rllib-runners)"
        )
    return specs


def machine_meta(args: argparse.Namespace) -> dict[str, Any]:
    """The first line of ``bench.jsonl``: the machine and the method."""
    return {
        "bench": "meta",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "repeats": args.repeats,
        "target_s": args.target_s,
    }


def run_specs(
    specs: Sequence[dict[str, Any]], meta: dict[str, Any], out: Path, peers_python: str | None
) -> list[dict[str, Any]]:
    """Measure every configuration, each in its own subprocess, appending each row to
    ``out/bench.jsonl`` as it comes (a run cut short keeps what it measured)."""
    from tqdm import tqdm

    rows: list[dict[str, Any]] = []
    with open(out / "bench.jsonl", "w", encoding="utf-8") as f:
        f.write(json.dumps(meta) + "\n")
        for spec in tqdm(specs, desc="bench", unit="config"):
            row = in_subprocess(dict(spec), peers_python)
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
    return rows


def write_report(
    rows: list[dict[str, Any]], meta: dict[str, Any], out: Path, command: str, n_configs: int
) -> list[str]:
    """Pool the PPO repeats, add the pooled rows to ``bench.jsonl``, write ``bench.md`` and
    the scaling plot (if ``step()`` was measured), print the report; the names written."""
    merged = merge_ppo_repeats(rows)
    with open(out / "bench.jsonl", "a", encoding="utf-8") as f:
        for row in merged:
            if row.get("merged_from"):
                f.write(json.dumps(row) + "\n")
    report = markdown_report(merged, meta, command, n_configs=n_configs)
    (out / "bench.md").write_text(report, encoding="utf-8")
    written = ["bench.jsonl", "bench.md"]
    if any(r.get("bench") == "env_step" and not failed(r) for r in merged):
        plot_scaling(merged, out / "scaling.png")
        written.append("scaling.png")
    print(report)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env bench``. Returns 0 if every configuration was measured, 1 if any was not
    (the report, still written, lists them). Raises ``CommandError`` for a bad input
    (``swarm_env.cli.main`` prints it as one line and returns 2); argparse errors exit 2."""
    args = build_parser().parse_args(argv)
    check_args(args)
    specs = plan_specs(args)
    out = output_dir(args.out or Path("bench"), overwrite=args.overwrite)
    check_targets(out, list(OUTPUT_FILES))
    meta = machine_meta(args)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_specs(specs, meta, out, args.peers_python)
    command = "swarm-env bench " + " ".join(argv if argv is not None else sys.argv[2:])
    written = write_report(rows, meta, out, command.strip(), len(specs))
    print(f"wrote {out}/: {', '.join(written)}")
    n_failed = sum(failed(r) for r in rows)
    if n_failed:
        print(
            f"swarm-env bench: {n_failed} of {len(rows)} configurations were not measured "
            f"(listed in {out / 'bench.md'})",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    sys.exit(cli_main(["bench", *sys.argv[1:]]))
