"""What ``n_neighbors="all"`` (K = N − 1) costs against the default K = 16: memory and speed.

For each K it prints the observation's size (floats per robot, bytes per step for all N
robots, float32), ``FlockingParams.estimated_bytes``, the peak memory a fresh process
grows by over construction, reset, three steps and ``metrics()`` (the calibration recipe
of the estimate in ``swarm_env/params.py``), and the time of one step with the rule policy
(``baselines.LeeChongPolicy``) in the loop, split into the policy's share and the env's:

    python scripts/k_all_cost.py                      # N = 100, fig7, 300 steps, 3 repeats
    python scripts/k_all_cost.py --n-robots 300 --memory-n 1000 2000

Times are CPU time of this process (``time.process_time``), not wall time, so that other
work on a shared machine slows them less; each memory figure is measured in its own
subprocess (peak RSS, ``ru_maxrss``), so one case's allocations do not hide another's. A
growth below the heap the imports already reserved reads 0 (the small cases).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

KS = ("16", "all")  # the default K and K = N − 1

MEMORY_PROBE = r"""
import json, resource, sys
import numpy as np
from swarm_env import flocking_v0
from swarm_env.params import FlockingParams
n, k, scenario = int(sys.argv[1]), sys.argv[2], sys.argv[3]
k = k if k == "all" else int(k)
params = FlockingParams(n_robots=n, n_neighbors=k, scenario=scenario)
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
env = flocking_v0.parallel_env(n_robots=n, n_neighbors=k, scenario=scenario)
env.reset(seed=0)
for _ in range(3):
    env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
env.unwrapped.metrics()
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"measured": peak - base, "estimated": params.estimated_bytes,
                  "K": params.n_neighbors}))
"""


def memory(n: int, k: str, scenario: str) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, "-c", MEMORY_PROBE, str(n), k, scenario],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return dict(json.loads(out.strip().splitlines()[-1]))


def episode_ms(n: int, k: str, scenario: str, steps: int, seed: int) -> tuple[float, float]:
    """One episode of ``steps`` steps with the rule policy: (ms per step, ms of it in the
    policy)."""
    from baselines import LeeChongPolicy
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(
        n_robots=n, n_neighbors=k if k == "all" else int(k), scenario=scenario, max_cycles=steps
    )
    policy = LeeChongPolicy(env)
    obs, _ = env.reset(seed=seed)
    in_policy = 0.0
    start = time.process_time()
    while env.agents:
        t0 = time.process_time()
        actions = policy(obs)
        in_policy += time.process_time() - t0
        obs, *_ = env.step(actions)
    total = time.process_time() - start
    return total / steps * 1e3, in_policy / steps * 1e3


def speed(n: int, scenario: str, steps: int, repeats: int) -> dict[str, dict[str, float]]:
    """Per K, the best of ``repeats`` episodes (the Ks alternate, so that a change of the
    machine's load hits both): ms per step in all, in the policy and in the env."""
    best = {k: (float("inf"), float("inf")) for k in KS}
    for r in range(repeats):
        for k in KS if r % 2 == 0 else KS[::-1]:
            total, policy = episode_ms(n, k, scenario, steps, r)
            if total < best[k][0]:
                best[k] = (total, policy)
    return {k: {"total_ms": t, "policy_ms": p, "env_ms": t - p} for k, (t, p) in best.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-robots", type=int, default=100)
    parser.add_argument("--scenario", default="fig7")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--memory-n",
        type=int,
        nargs="*",
        default=[1000, 2000],
        help="larger N at which the memory estimate is checked for K = N − 1 and K = 16",
    )
    args = parser.parse_args(argv)
    from swarm_env.params import FlockingParams

    n = args.n_robots
    print(
        f"N = {n}, {args.scenario}, rule policy, "
        f"best of {args.repeats} episodes of {args.steps} steps"
    )
    print(
        f"{'K':>10} {'obs floats':>10} {'obs KB/step':>11} {'ms/step':>8} "
        f"{'policy ms':>9} {'env ms':>7}"
    )
    rows = speed(n, args.scenario, args.steps, args.repeats)
    for k in KS:
        p = FlockingParams(n_robots=n, n_neighbors=k if k == "all" else int(k))
        s = rows[k]
        label = f"{k} ({p.n_neighbors})" if k == "all" else k
        print(
            f"{label:>10} {p.obs_dim:>10} {n * p.obs_dim * 4 / 1e3:>11.1f} "
            f"{s['total_ms']:>8.2f} {s['policy_ms']:>9.2f} {s['env_ms']:>7.2f}"
        )
    ratio = rows["all"]["total_ms"] / rows["16"]["total_ms"]
    print(f"K = N − 1 over K = 16: {ratio:.2f}× the time per step")
    print()
    print("memory: FlockingParams.estimated_bytes against the measured peak growth")
    print(f"{'N':>6} {'K':>6} {'estimated MB':>12} {'measured MB':>11} {'measured/est':>12}")
    for m in [n, *args.memory_n]:
        for k in KS:
            r = memory(m, k, args.scenario)
            print(
                f"{m:>6} {r['K']:>6} {r['estimated'] / 1e6:>12.1f} {r['measured'] / 1e6:>11.1f} "
                f"{r['measured'] / r['estimated']:>12.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
