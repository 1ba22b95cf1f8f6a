"""How many of a noisy hexagon's interior robots keep six robots at d_u (issue 22).

A perfect hexagon of 91 robots (61 interior) with 0.05 d_u noise starts 4 d_u behind the
open field's origin, turned by each angle to G, and runs ``steps`` steps under the rules;
one line per angle prints the robots with six at d_u at the end (of 61). The same episode
as tests/test_configurations.py's hexagon test (seed = the angle in degrees).

    python scripts/hexagon_check.py --goal direction               # the test's setting
    python scripts/hexagon_check.py --beyond 60                     # the default source
    python scripts/hexagon_check.py --beyond 60 --set drift_yields=0.9
    python scripts/hexagon_check.py --goal direction --set objective='"triangle"'
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from baselines import LeeChongPolicy
from swarm_env import flocking_v0, metrics
from swarm_env.scenarios import get_scenario


def hexagon(shells: int) -> np.ndarray:
    """A perfect hexagonal patch of side ``shells`` at spacing 1."""
    pts = [
        (q + 0.5 * r, r * math.sqrt(3.0) / 2)
        for q in range(-shells, shells + 1)
        for r in range(-shells, shells + 1)
        if abs(q + r) <= shells
    ]
    return np.array(pts)


def kept(angle: float, steps: int, goal: str, beyond: float | None, choices: dict) -> int:
    """Robots with six at d_u after ``steps`` steps, the hexagon turned by ``angle``°."""
    rng = np.random.default_rng(int(angle))
    base = hexagon(5)
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    start = base @ np.array([[c, -s], [s, c]]).T + rng.normal(0.0, 0.05, base.shape)
    sc = get_scenario("open")
    if beyond is not None:
        sc = sc.with_goal_point((0.0, sc.goal_offset + beyond))
    env = flocking_v0.parallel_env(scenario=sc, n_robots=len(base), max_cycles=steps, goal=goal)
    policy = LeeChongPolicy(env, **choices)
    obs, _ = env.reset(seed=int(angle), options={"positions": start + np.array([0.0, -4.0])})
    while env.agents:
        obs, *_ = env.step(policy(obs))
    return metrics.six_neighbor_count(env.unwrapped.world.positions)


def main() -> None:
    """Parse the arguments and print one line per angle."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--angles", type=float, nargs="+", default=[0.0, 10.0, 20.0, 30.0, 45.0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--goal", choices=("point", "direction"), default="point")
    ap.add_argument("--beyond", type=float, default=None, help="light source, d_u past the line")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    choices = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    for angle in args.angles:
        n = kept(angle, args.steps, args.goal, args.beyond, choices)
        print(f"{angle:g}°: {n} of 61 interior robots with six at d_u", flush=True)


if __name__ == "__main__":
    main()
