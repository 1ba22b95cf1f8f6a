"""Where the dense neighbour search stops beating the k-d tree (``sensing.DENSE_MAX``).

Times ``swarm_env.sensing.nearest_neighbors`` (K = 16, SB = 3.5) both ways on the same
positions, at robot counts around the crossover: dense NumPy (forced by raising
``DENSE_MAX``) and ``scipy.spatial.cKDTree`` (forced by lowering it). Robots are uniform in
a square sized to about one robot per 1.44 d_u², a lattice-like density. Checks that both
ways give the same neighbours. Median of 5 repeats of ~0.2 s after a warm-up
(``training.bench.timing.timed``); the machine is noisy, read the ratio.

    python scripts/neighbor_crossover.py [--n 16 24 32 40 48 56 64 100]
"""

from __future__ import annotations

import argparse

import numpy as np

from swarm_env import sensing
from training.bench.timing import timed


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=[16, 24, 32, 40, 48, 56, 64, 100])
    args = p.parse_args()
    rng = np.random.default_rng(0)
    default = sensing.DENSE_MAX
    print(f"DENSE_MAX = {default}\n")
    print("| N | dense µs | k-d tree µs | tree / dense |")
    print("|---|---|---|---|")
    try:
        for n in args.n:
            positions = rng.uniform(0.0, 1.2 * np.sqrt(n), (n, 2))
            result, cost = {}, {}
            for way, dense_max in (("dense", 10**9), ("tree", 0)):
                sensing.DENSE_MAX = dense_max
                result[way] = sensing.nearest_neighbors(positions, 16, 3.5)
                per, _, _ = timed(lambda p=positions: sensing.nearest_neighbors(p, 16, 3.5), 0.2, 5)
                cost[way] = 1e6 * per
            if not np.array_equal(result["dense"].index, result["tree"].index):
                raise SystemExit(f"N={n}: dense and tree neighbours differ")
            ratio = cost["tree"] / cost["dense"]
            print(f"| {n} | {cost['dense']:.1f} | {cost['tree']:.1f} | {ratio:.2f} |")
    finally:
        sensing.DENSE_MAX = default


if __name__ == "__main__":
    main()
