"""Trace the swarms of one episode: every so many steps, the largest swarm's size and the
other swarms' sizes and offsets along G from it.

    python scripts/swarm_trace.py model:docs/results/models/fig7_residual_swarm_s0 \
        --scenario fig7 --n-robots 100 --steps 1000 --seed 303

Any policy spec of ``swarm-env evaluate`` works (``rules``, ``model:PATH``, ...). The policy
acts through the PettingZoo API; swarms are ``swarm_env.metrics.swarm_labels`` at the link
distance (1+√3)/2 d_u, the metric's definition. A negative offset is a swarm behind the
largest one.
"""

from __future__ import annotations

import argparse

import numpy as np

from swarm_env import flocking_v0
from swarm_env.metrics import swarm_labels
from training.evaluation.specs import policy_from_spec


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", help="a policy spec (rules, model:PATH, ...)")
    parser.add_argument("--scenario", default="fig7")
    parser.add_argument("--n-robots", type=int, default=100)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=100, help="print every this many steps")
    args = parser.parse_args(argv)
    env = flocking_v0.parallel_env(
        scenario=args.scenario, n_robots=args.n_robots, max_cycles=args.steps
    )
    policy = policy_from_spec(args.policy)(env)
    obs, _ = env.reset(seed=args.seed)
    world = env.unwrapped.world
    link = env.unwrapped.params.link_distance
    print("step  swarms  largest  others (size: offset along G from the largest, d_u)")
    for t in range(1, args.steps + 1):
        obs, *_ = env.step(policy(obs))
        if t % args.every and t != args.steps:
            continue
        count, labels = swarm_labels(world.positions, link)
        sizes = np.bincount(labels)
        big = int(np.argmax(sizes))
        centres = np.array([world.positions[labels == k].mean(axis=0) for k in range(count)])
        offsets = (centres - centres[big]) @ world.goal_dir
        others = [f"{sizes[k]}: {offsets[k]:+.1f}" for k in range(count) if k != big]
        print(f"{t:4d}  {count:6d}  {sizes[big]:7d}  {', '.join(others) or '-'}")
        if not env.agents:
            break
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
