"""Issue 22's acceptance measures of the rule controller, one line per seed.

Runs ``LeeChongPolicy`` (the default reading, or the choices given with ``--set``) on a
named scenario at N robots and prints, per seed, at the end of the episode: robots with six
robots at d_u (``six``), ψ6 over the six nearest and the global |<ψ6>| (``psi6``,
``glob``), the swarms (``swarms``) and the most swarms seen at any 10th step (``max``),
the minimum pair distance over every step after t = 0 (``min_pair``) and at the end
(``end_pair``), the largest swarm's aspect ratio (``aspect``), the arrival fraction, the
lowest robot along G (``rear``: every robot past the obstacles when it exceeds the last
obstacle), obstacle contacts, and steps inside an obstacle (``inside``, counted at every
step from the world's own test).

    python scripts/lattice_check.py --scenario open --steps 1000 --seeds 0 1 2 3 4
    python scripts/lattice_check.py --scenario fig7 --steps 2000 --set objective=triangle
    python scripts/lattice_check.py --scenario open --goal direction   # G at infinity
    python scripts/lattice_check.py --scenario open --beyond 10         # the source nearer

``--beyond B`` puts the light source B d_u beyond the goal line (default: the scenario's
own, ``swarm_env.scenarios.LIGHT_SOURCE_BEYOND_GOAL_LINE``).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from baselines import LeeChongPolicy
from swarm_env import flocking_v0
from swarm_env import metrics as M
from swarm_env.scenarios import get_scenario


def episode(
    scenario: str,
    n_robots: int,
    seed: int,
    steps: int,
    choices: dict[str, Any],
    goal: str,
    beyond: float | None,
) -> dict[str, float]:
    """One episode's measures (module docstring)."""
    sc = get_scenario(scenario)
    if beyond is not None:
        sc = sc.with_goal_point(tuple(np.asarray(sc.goal_dir) * (sc.goal_offset + beyond)))
    env = flocking_v0.parallel_env(scenario=sc, n_robots=n_robots, max_cycles=steps, goal=goal)
    policy = LeeChongPolicy(env, **choices)
    obs, _ = env.reset(seed=seed)
    world = env.unwrapped.world
    link = env.unwrapped.params.link_distance
    min_pair, most, inside = np.inf, 1, 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        min_pair = min(min_pair, M.min_pair_distance(world.positions))
        inside += int(world.field.contains(world.positions).sum())
        if world.t % 10 == 0:
            most = max(most, M.n_components(world.positions, link))
    p = world.positions
    m = env.unwrapped.metrics()
    return {
        "six": M.six_neighbor_count(p),
        "psi6": m["psi6_six_nearest"],
        "glob": m["psi6_global"],
        "swarms": M.n_components(p, link),
        "max": most,
        "min_pair": min_pair,
        "end_pair": M.min_pair_distance(p),
        "aspect": M.largest_swarm_aspect_ratio(p, link),
        "arrival": m["arrival_fraction"],
        "rear": float((p @ np.asarray(sc.goal_dir)).min()),
        "contacts": m["obstacle_contacts"],
        "inside": inside,
    }


def main() -> None:
    """Parse the arguments, run each seed and print its line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="open")
    ap.add_argument("--n-robots", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--goal", choices=("point", "direction"), default="point")
    ap.add_argument("--beyond", type=float, default=None, help="light source, d_u past the line")
    ap.add_argument(
        "--set", nargs="*", default=[], metavar="FIELD=VALUE", help="ControllerChoices fields"
    )
    args = ap.parse_args()
    choices = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    for seed in args.seeds:
        start = time.perf_counter()
        r = episode(args.scenario, args.n_robots, seed, args.steps, choices, args.goal, args.beyond)
        text = " ".join(
            f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()
        )
        print(f"seed {seed}: {text} ({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
