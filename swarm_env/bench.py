"""``swarm-env bench``: how fast the env steps, measured as medians of timed repeats.

Each configuration gets a warm-up, then ``--repeats`` timed repeats of about ``--target-s``
seconds; the table reports the median. The machine is shared and noisy: compare ratios
measured in one run, never figures from different runs. Each robot count runs in a fresh
subprocess so its peak resident memory (RSS) is its own.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def timed(
    step: Callable[[], object], target_s: float, repeats: int, warm_s: float = 0.3
) -> tuple[float, list[float], int]:
    """Median seconds per call of ``step``, the raw repeat times, and calls per repeat."""
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < warm_s:
        step()
        n += 1
    per = (time.perf_counter() - t0) / n
    calls = max(3, min(200_000, int(target_s / per)))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / calls, times, calls


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_env_step(
    n_robots: int, scenario: str, policy: str, target_s: float, repeats: int, seed: int = 0
) -> dict[str, Any]:
    """``step()`` throughput of the PettingZoo env with random actions or the rule policy."""
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=n_robots, scenario=scenario, max_cycles=10**9)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    agents = list(env.agents)
    state: dict[str, Any] = {"obs": obs, "i": 0}
    if policy == "random":
        bank = [dict(zip(agents, rng.uniform(-1, 1, (n_robots, 2)))) for _ in range(16)]

        def step() -> None:
            state["i"] += 1
            env.step(bank[state["i"] % 16])

    elif policy == "rules":
        from baselines import LeeChongPolicy

        rules = LeeChongPolicy(env)

        def step() -> None:
            state["obs"] = env.step(rules(state["obs"]))[0]

    else:
        raise ValueError(f"policy must be 'random' or 'rules', got {policy!r}")
    per, times, calls = timed(step, target_s, repeats)
    return {
        "bench": "env_step",
        "scenario": scenario,
        "policy": policy,
        "n_robots": n_robots,
        "steps_per_repeat": calls,
        "repeat_s": [round(t, 4) for t in times],
        "ms_per_step": round(1e3 * per, 4),
        "env_steps_per_s": round(1.0 / per, 2),
        "robot_steps_per_s": round(n_robots / per, 1),
        "peak_rss_mb": round(peak_rss_mb(), 1),
    }


def worker(args: argparse.Namespace) -> int:
    """One measurement in this process; prints one JSON line."""
    out = bench_env_step(
        args.n[0], args.scenarios[0], args.policies[0], args.target_s, args.repeats
    )
    print(json.dumps(out), flush=True)
    return 0


def run_in_subprocess(n: int, scenario: str, policy: str, args: argparse.Namespace) -> dict:
    cmd = [
        sys.executable, "-m", "swarm_env.bench", "--worker",
        "--n", str(n), "--scenarios", scenario, "--policies", policy,
        "--target-s", str(args.target_s), "--repeats", str(args.repeats),
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"bench worker failed ({' '.join(cmd)}):\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def print_table(rows: Sequence[dict[str, Any]]) -> None:
    header = f"{'scenario':<9} {'policy':<7} {'N':>6} {'ms/step':>9} {'env-steps/s':>12} " \
             f"{'robot-steps/s':>14} {'RSS MB':>7}"  # fmt: skip
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['scenario']:<9} {r['policy']:<7} {r['n_robots']:>6} {r['ms_per_step']:>9.3f} "
            f"{r['env_steps_per_s']:>12,.1f} {r['robot_steps_per_s']:>14,.0f} "
            f"{r['peak_rss_mb']:>7.0f}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarm-env bench", description=__doc__)
    p.add_argument("--n", type=int, nargs="+", default=[10, 100, 1000, 10000])
    p.add_argument("--scenarios", nargs="+", default=["open", "fig7"])
    p.add_argument("--policies", nargs="+", default=["random", "rules"])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--target-s", type=float, default=1.0)
    p.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON lines output")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)
    meta = {
        "bench": "meta",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.processor() or platform.machine(),
        "cores": __import__("os").cpu_count(),
    }
    rows = []
    with open(args.out, "w") as f:
        f.write(json.dumps(meta) + "\n")
        for scenario in args.scenarios:
            for policy in args.policies:
                for n in args.n:
                    row = run_in_subprocess(n, scenario, policy, args)
                    rows.append(row)
                    f.write(json.dumps(row) + "\n")
                    print(json.dumps(row), file=sys.stderr, flush=True)
    print_table(rows)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
