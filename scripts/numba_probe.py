"""How much would a compiled kernel (numba) gain on the two hottest small-N NumPy paths?

A probe, not a feature: numba is *not* a dependency of the package, and nothing here is
imported by it. It measures, on inputs taken from the real env, two plain-loop ``@njit``
kernels against the package's own functions:

- ``nearest_neighbors``: ``swarm_env.sensing.nearest_neighbors(positions, k, radius)``, the
  K nearest robots within SB (index N / distance inf in unused slots, nearest first, ties by
  robot index). The package is dense NumPy up to ``DENSE_MAX`` (48) robots and a
  ``cKDTree`` above; the numba kernel is the dense O(N^2) search at every N (with a
  sorted top-K insertion instead of a full sort), so at N = 100 and 1000 it is a dense
  kernel against the k-d tree.
- ``detects_other_swarm``: ``baselines.lee_chong.detects_other_swarm``, which links the
  robot (node 0, at the origin) and the robots it sees when at most ``link_distance`` apart
  and marks the visible robots not reachable from node 0 as another swarm. The numba kernel
  is a flood fill per robot, in float32 as the package (its link test is on complex64).
  It is given every robot's observation (all N rows), and the package side is timed through
  the public ``detects_other_swarm``, its (N, K, 2) to complex conversion included; the
  policy itself calls the complex-number core (``unification.other_swarm_slots``) on the
  rows that see a robot and no obstacle.

Inputs: ``flocking_v0.parallel_env(n_robots=N, scenario="fig7")`` run for 100 steps with
``LeeChongPolicy``, for N = 10, 40, 100, 1000. The numba results must equal the package's
(index and detected/other exactly, distances allclose) or the script stops with exit 1.

Timing: ``training.bench.timing.timed``, a warm-up (JIT compilation done before, and reported
apart), then the median of 5 repeats of about 0.3 s. The machine is shared and noisy: read
the ratios, not the absolute figures.

Run, from the repository root, with a Python that has numba (kept out of the package; e.g.
the peers venv of docs/performance.md, ``peers-venv/bin/pip install numba``)::

    peers-venv/bin/python scripts/numba_probe.py

Without numba it prints how to get it and exits 2.
"""

from __future__ import annotations

import math
import platform
import sys
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np

try:
    import numba
    from numba import njit
except ImportError:
    print("numba is not installed: `pip install numba` (into a venv, not the package's deps)")
    sys.exit(2)

from baselines import LeeChongPolicy
from baselines.lee_chong import detects_other_swarm
from swarm_env import flocking_v0
from swarm_env.sensing import DENSE_MAX, nearest_neighbors
from training.bench.timing import timed

SIZES = (10, 40, 100, 1000)
STEPS = 100
REPEATS = 5
TARGET_S = 0.3


# ---- the kernels ----------------------------------------------------------------------------
@njit(cache=False)
def nn_dense(positions: np.ndarray, k: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense K-nearest within ``radius``: (index (N, K), distance (N, K)), as the package."""
    n = positions.shape[0]
    index = np.full((n, k), n, dtype=np.intp)
    dist = np.full((n, k), np.inf)
    if k == 0:
        return index, dist
    for i in range(n):
        xi, yi = positions[i, 0], positions[i, 1]
        count = 0
        for j in range(n):
            if j == i:
                continue
            dx = xi - positions[j, 0]
            dy = yi - positions[j, 1]
            d = math.sqrt(dx * dx + dy * dy)  # same operations, same order as the package
            if not d <= radius:
                continue
            if count == k and not d < dist[i, k - 1]:
                continue  # not nearer than the K-th (an equal one has a larger index)
            # Insert after every slot with distance <= d: ties stay in index order.
            pos = count if count < k else k - 1
            while pos > 0 and dist[i, pos - 1] > d:
                dist[i, pos] = dist[i, pos - 1]
                index[i, pos] = index[i, pos - 1]
                pos -= 1
            dist[i, pos] = d
            index[i, pos] = j
            if count < k:
                count += 1
    return index, dist


@njit(cache=False)
def other_swarm_flood(
    neighbors: np.ndarray, mask: np.ndarray, link: np.float32, min_size: int
) -> tuple[np.ndarray, np.ndarray]:
    """(detected (N,), other (N, K)) by a flood fill from node 0 per robot, in float32."""
    n, k = mask.shape
    detected = np.zeros(n, dtype=np.bool_)
    other = np.zeros((n, k), dtype=np.bool_)
    xs = np.zeros(k + 1, dtype=np.float32)  # node 0 is the robot, at the origin
    ys = np.zeros(k + 1, dtype=np.float32)
    valid = np.zeros(k + 1, dtype=np.bool_)
    reached = np.zeros(k + 1, dtype=np.bool_)
    stack = np.zeros(k + 1, dtype=np.intp)
    valid[0] = True
    for i in range(n):
        for j in range(k):
            xs[j + 1] = np.float32(neighbors[i, 2 * j])
            ys[j + 1] = np.float32(neighbors[i, 2 * j + 1])
            valid[j + 1] = mask[i, j]
            reached[j + 1] = False
        reached[0] = True
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            a = stack[top]
            for b in range(1, k + 1):
                if reached[b] or not valid[b]:
                    continue
                dx = xs[a] - xs[b]  # float32, as complex64 subtraction
                dy = ys[a] - ys[b]
                # |dx + i dy| rounded to float32 (hypotf), compared in float32.
                r = np.float32(math.sqrt(np.float64(dx) ** 2 + np.float64(dy) ** 2))
                if r <= link:
                    reached[b] = True
                    stack[top] = b
                    top += 1
        count = 0
        for j in range(k):
            if valid[j + 1] and not reached[j + 1]:
                other[i, j] = True
                count += 1
        detected[i] = count >= min_size
    return detected, other


# ---- inputs, checks, timing -----------------------------------------------------------------
def realistic_state(n_robots: int) -> tuple[Any, np.ndarray, np.ndarray]:
    """The env after ``STEPS`` steps of the rule policy: (policy, positions, obs batch)."""
    env = flocking_v0.parallel_env(n_robots=n_robots, scenario="fig7", max_cycles=10**9)
    obs, _ = env.reset(seed=0)
    policy = LeeChongPolicy(env)
    for _ in range(STEPS):
        obs = env.step(policy(obs))[0]
    batch = np.stack(list(obs.values())).astype(np.float64)  # as the policy reads it
    return policy, env.unwrapped.world.positions.copy(), batch


def fail(what: str, n: int, detail: str) -> None:
    """Stop the probe, loudly: a faster kernel that gives other results measures nothing."""
    print(f"MISMATCH: {what} at N={n}: {detail}", file=sys.stderr)
    sys.exit(1)


def check(n: int, positions: np.ndarray, neighbors: np.ndarray, mask: np.ndarray, p: Any) -> str:
    """Fail unless both numba kernels give the package's results; a summary line if they do.

    ``p`` holds ``k``, ``sb``, ``link`` and ``min_size`` (the policy's values).
    """
    ref = nearest_neighbors(positions, p.k, p.sb)
    index, dist = nn_dense(positions, p.k, p.sb)
    if not np.array_equal(index, ref.index):
        bad = np.argwhere(index != ref.index)[:3].tolist()
        fail("nearest_neighbors index", n, f"first differing [row, slot]: {bad}")
    if not np.allclose(dist, ref.distance, rtol=1e-12, atol=1e-12):  # inf == inf
        fail("nearest_neighbors distance", n, f"max |diff| {np.nanmax(abs(dist - ref.distance))}")
    # The policy's link distance rarely splits a real flock, so the flood fill is also
    # checked at shorter links (min_size 1), where many robots see several components.
    detected = {}
    for factor, min_size in ((1.0, p.min_size), (0.9, 1), (0.7, 1), (0.5, 1)):
        link = factor * p.link  # a Python float: the package compares it in float32
        seen_ref, other_ref = detects_other_swarm(
            neighbors, mask, link_distance=link, min_size=min_size
        )
        seen, other = other_swarm_flood(neighbors, mask, np.float32(link), min_size)
        if not (np.array_equal(seen, seen_ref) and np.array_equal(other, other_ref)):
            fail(
                f"detects_other_swarm (link {factor} x default, min_size {min_size})",
                n,
                f"detected differs in {int((seen != seen_ref).sum())} rows, "
                f"other in {int((other != other_ref).sum())} slots",
            )
        detected[factor] = int(seen_ref.sum())
    return (
        f"N={n}: results equal; a robot sees {mask.sum(axis=1).mean():.1f} robots on average; "
        f"{detected[1.0]} of {n} detect another swarm ({detected[0.5]} at half the link "
        "distance and min_size 1)"
    )


def compile_seconds(fn: Callable[[], object]) -> float:
    """Wall time of the first call (numba compiles on it)."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def probe(n: int, compile_s: dict[str, float]) -> list[tuple[str, int, float, float]]:
    """Check and time both kernels at N = ``n``: rows of (kernel, N, numpy µs, numba µs).
    The first call compiles the kernels and records the time in ``compile_s``."""
    policy, positions, batch = realistic_state(n)
    fp, c = policy.params, policy.choices
    p = SimpleNamespace(
        k=fp.n_neighbors,
        sb=fp.sensing_radius,
        link=c.link_factor * fp.d_u,
        min_size=c.min_other_swarm,
    )
    neighbors = np.ascontiguousarray(batch[:, policy.layout.neighbors])  # (N, 2K)
    mask = batch[:, policy.layout.neighbor_mask] > 0.5  # (N, K), as the policy passes it
    link32 = np.float32(p.link)

    def nn_numpy() -> object:
        return nearest_neighbors(positions, p.k, p.sb)

    def nn_numba() -> object:
        return nn_dense(positions, p.k, p.sb)

    def other_numpy() -> object:
        return detects_other_swarm(neighbors, mask, link_distance=p.link, min_size=p.min_size)

    def other_numba() -> object:
        return other_swarm_flood(neighbors, mask, link32, p.min_size)

    if not compile_s:
        compile_s["nearest_neighbors"] = compile_seconds(nn_numba)
        compile_s["detects_other_swarm"] = compile_seconds(other_numba)
    summary = check(n, positions, neighbors, mask, p)

    nn_kind = "dense" if n <= DENSE_MAX else "cKDTree"
    rows = []
    for name, f_np, f_nb in (
        (f"nearest_neighbors (numpy {nn_kind})", nn_numpy, nn_numba),
        ("detects_other_swarm", other_numpy, other_numba),
    ):
        t_np = timed(f_np, TARGET_S, REPEATS)[0]
        t_nb = timed(f_nb, TARGET_S, REPEATS)[0]
        rows.append((name, n, 1e6 * t_np, 1e6 * t_nb))
    print(summary, flush=True)
    return rows


def main() -> None:
    compile_s: dict[str, float] = {}
    rows = [row for n in SIZES for row in probe(n, compile_s)]
    print()
    print("| kernel | N | numpy µs | numba µs | speed-up |")
    print("|---|---|---|---|---|")
    for name, n, us_np, us_nb in sorted(rows, key=lambda r: (r[0].split()[0], r[1])):
        print(f"| {name} | {n:,} | {us_np:,.1f} | {us_nb:,.1f} | {us_np / us_nb:.1f}× |")
    print()
    print(
        "numba compile (first call, not in the timings): "
        + ", ".join(f"{name} {s:.2f} s" for name, s in compile_s.items())
    )
    print(
        f"numba {numba.__version__}, numpy {np.__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}; medians of {REPEATS} repeats of ~{TARGET_S} s after a warm-up. "
        "The numba nearest_neighbors is dense O(N^2) at every N; the package's is dense up to "
        f"{DENSE_MAX} robots, a cKDTree above."
    )


if __name__ == "__main__":
    main()
