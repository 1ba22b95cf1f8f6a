"""Soak test: the rule policy on a world with a moving obstacle, for millions of robot-steps.

Runs ``baselines.LeeChongPolicy`` on ``flocking_v0.parallel_env`` (``fig9`` and 100 robots
by default: its block moves across the swarm's path), episode after episode, through the
public dict API, and watches two things a long training run depends on:

- **memory**: the resident set size (``VmRSS`` of ``/proc/self/status``) must stay flat. The
  baseline is taken after the first episode (imports, caches and the allocator's pools
  settle during it); the run fails if RSS grows more than ``--rss-tolerance-kb`` above it.
- **numbers**: every observation, reward and robot position, and each episode's metrics,
  are counted for NaN and inf; the run fails if any appears.

It prints one line per ``--report-every`` robot-steps and a final ``soak: PASS`` or
``soak: FAIL`` line, and exits 0 on a pass, 1 on a failure (2 on a bad argument).

    python scripts/soak.py                         # 10^6 robot-steps, fig9, 100 robots
    python scripts/soak.py --robot-steps 4000000   # what docs/robustness.md reports
    python scripts/soak.py --obs-noise 0.05 0.05 --action-noise 0.1 \
        --sensing-radius-spread 0.2 --failure-rate 0.0005   # every robustness option on

The robustness options are those of ``swarm-env evaluate`` (docs/environment.md); a robot
that fails leaves the episode, and the episode ends when its last robot has failed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines import LeeChongPolicy
from swarm_env import SCENARIOS, flocking_v0
from swarm_env.clitools import (
    CommandError,
    Parser,
    add_robustness_arguments,
    nonnegative_int,
    positive_int,
    robustness_kwargs,
)


def rss_kb() -> int:
    """This process's resident set size in kB, from /proc/self/status (Linux)."""
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS line in /proc/self/status")


def nonfinite(values: np.ndarray) -> int:
    """How many entries of a float array are NaN or inf."""
    return int(values.size - np.count_nonzero(np.isfinite(values)))


def nonfinite_metrics(metrics: dict[str, Any]) -> int:
    """NaN or inf among the numbers of ``env.unwrapped.metrics()`` (lists included)."""
    count = 0
    for value in metrics.values():
        array = np.asarray(value)
        if array.dtype.kind in "fc":
            count += nonfinite(array)
    return count


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = Parser(prog="soak.py", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--robot-steps",
        type=positive_int,
        default=10**6,
        help="robot-steps to run: steps x robots (default 10^6)",
    )
    parser.add_argument("--n-robots", type=positive_int, default=100)
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="fig9")
    parser.add_argument(
        "--max-cycles", type=positive_int, default=1000, help="steps per episode (default 1000)"
    )
    parser.add_argument(
        "--seed", type=nonnegative_int, default=0, help="episode k is reset with seed + k"
    )
    parser.add_argument(
        "--report-every",
        type=positive_int,
        default=250_000,
        help="print a line every this many robot-steps",
    )
    parser.add_argument(
        "--rss-tolerance-kb",
        type=nonnegative_int,
        default=8192,
        help="allowed RSS growth above the baseline, kB (default 8192)",
    )
    add_robustness_arguments(parser)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(argv)
    try:
        robust = robustness_kwargs(args)
        env = flocking_v0.parallel_env(
            n_robots=args.n_robots, scenario=args.scenario, max_cycles=args.max_cycles, **robust
        )
    except (CommandError, ValueError) as e:
        print(f"soak.py: {e}", file=sys.stderr)
        return 2
    policy = LeeChongPolicy(env)
    n = args.n_robots
    steps = math.ceil(args.robot_steps / n)
    moving = env.unwrapped.world.field.has_moving
    print(
        f"soak: {args.scenario} ({'a moving obstacle' if moving else 'no moving obstacle'}), "
        f"{n} robots, {steps} steps = {steps * n} robot-steps, "
        f"episodes of {args.max_cycles} steps, seeds {args.seed}+k, robustness: "
        + (", ".join(f"{k}={v}" for k, v in robust.items()) or "off")
    )
    print(
        f"{'robot-steps':>12} {'episodes':>8} {'RSS kB':>8} {'NaN/inf obs':>11} "
        f"{'rewards':>7} {'positions':>9} {'metrics':>7} {'s':>6}"
    )
    bad = {"obs": 0, "rewards": 0, "positions": 0, "metrics": 0}
    start = time.perf_counter()
    rss_first = rss_kb()
    baseline: int | None = None
    rss_max = rss_first
    episodes = 0
    failed = 0
    next_report = args.report_every
    obs, _ = env.reset(seed=args.seed)

    def report(done: int) -> None:
        print(
            f"{done:>12} {episodes:>8} {rss_kb():>8} {bad['obs']:>11} {bad['rewards']:>7} "
            f"{bad['positions']:>9} {bad['metrics']:>7} {time.perf_counter() - start:>6.0f}",
            flush=True,
        )

    for step in range(1, steps + 1):
        obs, rewards, terminations, _, _ = env.step(policy(obs))
        failed += sum(terminations.values())  # a termination is a robot's failure
        bad["obs"] += nonfinite(np.stack(list(obs.values())))
        bad["rewards"] += nonfinite(np.fromiter(rewards.values(), np.float64, len(rewards)))
        bad["positions"] += nonfinite(env.unwrapped.positions)
        if not env.agents:
            bad["metrics"] += nonfinite_metrics(env.unwrapped.metrics())
            episodes += 1
            if baseline is None:
                baseline = rss_kb()
            obs, _ = env.reset(seed=args.seed + episodes)
        rss_max = max(rss_max, rss_kb()) if step % 100 == 0 else rss_max
        if step * n >= next_report or step == steps:
            report(step * n)
            next_report += args.report_every

    rss_end = rss_kb()
    rss_max = max(rss_max, rss_end)
    if baseline is None:  # the run was shorter than one episode
        baseline = rss_first
    growth = rss_max - baseline
    nan_total = sum(bad.values())
    failures = []
    if nan_total:
        failures.append(f"{nan_total} NaN/inf values ({bad})")
    if growth > args.rss_tolerance_kb:
        failures.append(f"RSS grew {growth} kB > tolerance {args.rss_tolerance_kb} kB")
    verdict = "FAIL: " + "; ".join(failures) if failures else "PASS"
    print(
        f"soak: {verdict} | {steps * n} robot-steps, {episodes} episodes, "
        f"{time.perf_counter() - start:.0f} s | RSS kB: start {rss_first}, "
        f"after episode 1 {baseline}, max {rss_max}, end {rss_end} "
        f"(growth {growth:+d}, tolerance {args.rss_tolerance_kb}) | NaN/inf: {nan_total} | "
        f"robots failed: {failed}"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
