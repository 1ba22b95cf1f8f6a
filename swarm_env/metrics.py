"""Metrics of a swarm's state: plain functions of positions (and obstacle polygons).

Every policy (the rule controller, a learned policy, a random one) is scored by these same
functions, so each quantity has exactly one definition, stated in its docstring. They take
world-frame arrays only: no environment, no policy, no robot identities.

Conventions used throughout:

- ``positions`` is an ``(N, 2)`` float array; ``dist`` is the Euclidean distance.
- "Within r" means ``dist <= r`` (inclusive). Every inclusive comparison allows a float
  slack of ``1e-9`` times its length scale, so that a pair placed exactly on a boundary by
  hand (e.g. at ``(1 + δ)·d_u``) counts whatever the rounding.
- Neighbour queries use ``scipy.spatial.cKDTree``; nothing builds an ``N×N`` dense matrix,
  so every function handles N = 1 .. 10,000 robots.
- Coordinates and lengths must lie within ±1e150, so that squared distances stay finite;
  larger inputs raise ``ValueError``.
- NaN means "undefined for this state" (e.g. no robot has two robots within SB); ``inf``
  means "no such pair or obstacle" (e.g. ``min_pair_distance`` of one robot).

Paper: Lee & Chong (2008), "Adaptive Flocking of Robot Swarms"; equations cited by number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from swarm_env.checks import as_float, as_int, not_real, real_array

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
SecondNeighbor = Literal["nearest", "shortest_path"]
Pairs = tuple[IntArray, IntArray, FloatArray]  # (i, j, dist) of unordered pairs, i < j

# Coordinates and lengths up to this: differences of two of them, squared and summed, stay
# finite in float64 (1e308).
_MAX_LENGTH = 1e150
# Relative float slack on inclusive boundaries (see the module docstring).
_REL_SLACK = 1e-9
# A robot whose displacement is at most this (world units) "did not move" (order_parameter).
_MIN_DISPLACEMENT = 1e-12

__all__ = [
    "INTERACTION_RANGE_DU",
    "PSI6_NEAREST",
    "SPLIT_HOLD_STEPS",
    "arrival_fraction",
    "close_pairs",
    "cohesion_radius",
    "debounced_counts",
    "deviation_energy",
    "distance_matrix_error",
    "goal_progress",
    "hexatic_order",
    "hexatic_per_robot",
    "largest_swarm_aspect_ratio",
    "link_length_error",
    "lyapunov_terms",
    "min_pair_distance",
    "n_components",
    "neighbor_histogram",
    "neighbors_at_du",
    "obstacle_clearance",
    "obstacle_distances",
    "order_parameter",
    "pair_distances_within",
    "psi6_global",
    "psi6_global_modulus",
    "psi6_local",
    "psi6_mean_modulus",
    "psi6_per_robot",
    "psi6_six_nearest",
    "relative_connectivity",
    "six_neighbor_count",
    "split_merge_events",
    "split_merge_events_debounced",
    "summary",
    "swarm_aspect_ratios",
    "swarm_labels",
    "triangle_errors",
    "velocity_mismatch",
]


# ---- helpers --------------------------------------------------------------------------------
def _as_positions(positions: ArrayLike, name: str = "positions") -> FloatArray:
    """Validate and convert to a float64 ``(N, 2)`` array (N may be 0) of real numbers."""
    # Real numbers only (swarm_env.checks' rule): complex values would lose their
    # imaginary part in the conversion.
    arr = real_array(positions)
    if arr is None:
        if np.size(positions) == 0:  # empty, of whatever dtype: no robots
            arr = np.zeros((0, 2))
        else:
            raise ValueError(f"{name} must be real numbers, got {not_real(positions)}")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if not np.all(np.abs(arr) <= _MAX_LENGTH):  # False for NaN too
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
        raise ValueError(f"{name} must lie within ±{_MAX_LENGTH:g} (squared distances overflow)")
    return arr


def _positive(value: float, name: str) -> float:
    return as_float(name, value, gt=0, le=_MAX_LENGTH)


def _norm(v: FloatArray) -> FloatArray:
    """Euclidean norm over the last axis. One formula everywhere, so that a pair gets
    bit-identical distances in every function and boundary decisions agree."""
    return np.asarray(np.sqrt(np.einsum("...k,...k->...", v, v)), dtype=np.float64)


def _unit(goal_dir: ArrayLike) -> FloatArray:
    g = np.asarray(goal_dir, dtype=np.float64).reshape(-1)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        raise ValueError(f"goal_dir must be a finite 2-vector, got {goal_dir!r}")
    n = float(np.hypot(g[0], g[1]))
    if n == 0.0:
        raise ValueError("goal_dir must be nonzero")
    return g / n


def _k_nearest_others(
    tree: cKDTree, pos: FloatArray, rows: IntArray, k: int, radius: float
) -> tuple[IntArray, FloatArray]:
    """The k nearest *other* robots of robots ``rows`` within ``radius`` (inclusive).

    Returns ``(idx (R, k), dist (R, k))``, nearest first; empty slots have ``idx = -1`` and
    ``dist = inf``. Robot i itself is removed by index, not by "distance 0": coincident
    robots also sit at distance 0 and the tree orders ties arbitrarily.
    """
    n = len(pos)
    k_query = min(k + 1, n)
    # cKDTree.query's bound is strict (<): inflate it and apply the inclusive test here.
    _, idx = tree.query(pos[rows], k=k_query, distance_upper_bound=radius * (1 + 4 * _REL_SLACK))
    idx = np.asarray(idx, dtype=np.intp).reshape(len(rows), k_query)
    valid = (idx < n) & (idx != rows[:, None])
    safe = np.where(valid, idx, 0)
    dist = _norm(pos[safe] - pos[rows][:, None, :])
    valid &= dist <= radius * (1 + _REL_SLACK)
    dist = np.where(valid, dist, np.inf)
    # Stable sort on distance: self and dropped slots (inf) go last, tree order kept on ties.
    order = np.argsort(dist, axis=1, kind="stable")
    dist = np.take_along_axis(dist, order, axis=1)
    idx = np.take_along_axis(np.where(valid, idx, -1), order, axis=1)
    if idx.shape[1] < k:  # fewer robots than k + 1 in the swarm: pad
        pad = k - idx.shape[1]
        idx = np.pad(idx, ((0, 0), (0, pad)), constant_values=-1)
        dist = np.pad(dist, ((0, 0), (0, pad)), constant_values=np.inf)
    return idx[:, :k], dist[:, :k]


def _triangle_neighbors(
    pos: FloatArray, sensing_radius: float, second_neighbor: str
) -> tuple[IntArray, IntArray]:
    """The robots (s1, s2) that form T_i with robot i (see ``triangle_errors``); -1 for a
    robot with fewer than two robots within SB."""
    if second_neighbor not in ("nearest", "shortest_path"):
        raise ValueError(
            f"second_neighbor must be 'nearest' or 'shortest_path', got {second_neighbor!r}"
        )
    n = len(pos)
    s1 = np.full(n, -1, dtype=np.intp)
    s2 = np.full(n, -1, dtype=np.intp)
    if n < 3:
        return s1, s2  # nobody has two other robots
    tree = cKDTree(pos)
    everyone = np.arange(n, dtype=np.intp)
    idx, dist = _k_nearest_others(tree, pos, everyone, 2, sensing_radius)
    rows = np.flatnonzero(idx[:, 1] >= 0)
    s1[rows] = idx[rows, 0]
    s2[rows] = idx[rows, 1]
    if second_neighbor == "nearest" or len(rows) == 0:
        return s1, s2

    # "shortest_path" (paper §4.1, Fig. 4(b)): s2 minimises dist(s1, s2) + dist(s2, i).
    # Candidate bound: with r1 = dist(i, s1) and r2 = dist(i, second nearest), the second
    # nearest costs <= r2 + (r1 + r2), and a robot at distance ρ costs >= 2ρ - r1, so a better
    # s2 lies within ρ <= r1 + r2. Query the k nearest, doubling k only for the robots whose
    # k-th neighbour is still inside that bound (a few rounds; no loop over robots).
    bound = np.minimum(dist[rows, 0] + dist[rows, 1], sensing_radius)
    best = s2[rows].copy()
    best_cost = dist[rows, 1] + _norm(pos[best] - pos[s1[rows]])
    todo = np.arange(len(rows))
    k = 8
    while len(todo):
        k_eff = min(k, n - 1)
        r = rows[todo]
        cand, cdist = _k_nearest_others(tree, pos, r, k_eff, sensing_radius)
        ok = (cand >= 0) & (cand != s1[r][:, None]) & (cdist <= bound[todo, None])
        safe = np.where(ok, cand, 0)
        cost = np.where(ok, cdist + _norm(pos[safe] - pos[s1[r]][:, None, :]), np.inf)
        j = np.argmin(cost, axis=1)  # first minimum: the nearer robot wins a tie
        c = cost[np.arange(len(todo)), j]
        better = c < best_cost[todo]
        best_cost[todo[better]] = c[better]
        best[todo[better]] = cand[np.arange(len(todo)), j][better]
        # More candidates can exist only where the last slot is a robot still inside the bound.
        more = (cand[:, -1] >= 0) & (cdist[:, -1] <= bound[todo]) & (k_eff < n - 1)
        todo = todo[more]
        k *= 2
    s2[rows] = best
    return s1, s2


# ---- pairs and neighbours at d_u ------------------------------------------------------------
def pair_distances_within(positions: ArrayLike, radius: float) -> Pairs:
    """All unordered pairs of robots with ``dist <= radius``.

    Definition: the pairs (i, j) with i < j and ``dist(p_i, p_j) <= radius`` (float slack
    ``1e-9·radius``), sorted by (i, j).

    Args:
        positions: ``(N, 2)`` robot positions.
        radius: the pair distance bound, > 0.

    Returns:
        ``(i (P,), j (P,), dist (P,))``.
    """
    return _pairs_within(_as_positions(positions), _positive(radius, "radius"))


def _pairs_within(pos: FloatArray, r: float) -> Pairs:
    """``pair_distances_within`` of validated inputs."""
    if len(pos) < 2:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty.copy(), np.zeros(0)
    # The tree's test is inclusive, but its rounding may differ from ours: query a hair wider
    # and decide with _norm, so every function sees the same pairs.
    pairs = cKDTree(pos).query_pairs(r * (1 + 4 * _REL_SLACK), output_type="ndarray")
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    i = np.minimum(pairs[:, 0], pairs[:, 1])
    j = np.maximum(pairs[:, 0], pairs[:, 1])
    dist = _norm(pos[j] - pos[i])
    keep = dist <= r * (1 + _REL_SLACK)
    i, j, dist = i[keep], j[keep], dist[keep]
    order = np.lexsort((j, i))
    return i[order], j[order], dist[order]


def _subset(pairs: Pairs, r: float) -> Pairs:
    """The pairs of ``pairs`` (from ``_pairs_within`` of a radius >= r) within r: exactly
    ``_pairs_within(pos, r)``, in the same order, by the same test on the same distances."""
    i, j, dist = pairs
    keep = dist <= r * (1 + _REL_SLACK)
    return i[keep], j[keep], dist[keep]


def neighbors_at_du(positions: ArrayLike, d_u: float = 1.0, tolerance: float = 0.1) -> IntArray:
    """Number of robots at the uniform distance d_u from each robot (paper Figs. 8 and 11).

    Definition: for robot i, the number of robots j ≠ i with ``|dist(p_i, p_j) - d_u| <=
    tolerance·d_u`` (float slack ``1e-9·d_u``). With the default δ = 0.1 a pair at 0.9..1.1
    d_u counts. In a perfect triangular lattice an interior robot has 6.

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance, > 0.
        tolerance: δ, a fraction of d_u, >= 0.

    Returns:
        ``(N,)`` int counts.
    """
    pos = _as_positions(positions)
    du = _positive(d_u, "d_u")
    tol = _tolerance(tolerance)
    return _counts_at_du(len(pos), pair_distances_within(pos, (1 + tol) * du), du, tol)


def _tolerance(tolerance: float) -> float:
    tol = float(tolerance)
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    return tol


def _counts_at_du(n: int, pairs: Pairs, du: float, tol: float) -> IntArray:
    """``neighbors_at_du`` from the pairs within a radius >= (1 + tol)·d_u."""
    i, j, dist = _subset(pairs, (1 + tol) * du)
    at = np.abs(dist - du) <= tol * du + _REL_SLACK * du
    return (np.bincount(i[at], minlength=n) + np.bincount(j[at], minlength=n)).astype(np.intp)


def six_neighbor_count(positions: ArrayLike, d_u: float = 1.0, tolerance: float = 0.1) -> int:
    """Number of robots with exactly 6 robots at d_u (the paper's "robots accompanied by 6
    neighboring robots", §5).

    Definition: the number of robots i whose ``neighbors_at_du`` count (same d_u, same
    tolerance δ: ``|dist − d_u| <= δ·d_u``) is exactly 6. This is ``neighbor_histogram(...)
    [6]`` whenever no robot has 7 or more robots at d_u (the histogram clips those into its
    last bin; they are not counted here). In a perfect triangular lattice at spacing d_u it
    is the number of interior robots.

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance, > 0.
        tolerance: δ, a fraction of d_u, >= 0.

    Returns:
        An int in 0 .. N.
    """
    return int(np.count_nonzero(neighbors_at_du(positions, d_u, tolerance) == 6))


# ---- local hexagonal order ψ6 ----------------------------------------------------------------
# Robots with fewer neighbours than this have no ψ6: with 1 or 2 the modulus is 1 or is set
# by a single angle, which says nothing about a hexagonal arrangement.
_HEXATIC_MIN_NEIGHBORS = 3


def hexatic_per_robot(
    positions: ArrayLike, d_u: float = 1.0, radius_factor: float = 1.2
) -> FloatArray:
    """Per-robot local bond-orientational (hexatic) order |ψ6|.

    Definition: the neighbours of robot i are the robots j ≠ i with ``0 < dist(p_i, p_j) <=
    radius_factor·d_u`` (float slack ``1e-9`` of that radius; a robot at the very same point
    has no direction and is left out); n_i is their number. With θ_ij the angle of
    ``p_j − p_i`` from the x axis (the modulus does not depend on the axis), ``ψ6_i =
    |(1/n_i) Σ_j exp(6i·θ_ij)|`` for a robot with ``n_i >= 3``, NaN for a robot with
    fewer; in [0, 1]. 1 for every such robot of a perfect triangular lattice at spacing d_u,
    interior or edge (its bonds are all multiples of 60° apart), 0 for an interior robot of
    a square lattice (bonds 90° apart: e^{6iθ} = 1, −1, 1, −1).

    The default radius 1.2·d_u holds the six lattice neighbours at d_u with 20 % slack and
    leaves out the next lattice distance, √3·d_u.

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance, > 0.
        radius_factor: the neighbour radius in units of d_u, > 0.

    Returns:
        ``(N,)`` float, NaN where undefined.
    """
    pos = _as_positions(positions)
    r = _hexatic_radius(d_u, radius_factor)
    return _hexatic_from_pairs(pos, pair_distances_within(pos, r), r)


def hexatic_order(positions: ArrayLike, d_u: float = 1.0, radius_factor: float = 1.2) -> float:
    """Mean local hexatic order of the swarm.

    Definition: the mean of ``hexatic_per_robot`` (ψ6_i over the robots with at least 3
    neighbours within ``radius_factor·d_u``); robots with fewer are left out; NaN if no
    robot has 3. 1 for a perfect triangular lattice at spacing d_u, 0 for the interior of a
    square lattice.

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance, > 0.
        radius_factor: the neighbour radius in units of d_u, > 0.

    Returns:
        A float in [0, 1], or NaN.
    """
    return _nanmean(hexatic_per_robot(positions, d_u, radius_factor))


def _hexatic_radius(d_u: float, radius_factor: float) -> float:
    du = _positive(d_u, "d_u")
    factor = as_float("radius_factor", radius_factor, gt=0, le=_MAX_LENGTH)
    return as_float("radius_factor·d_u", factor * du, gt=0, le=_MAX_LENGTH)


def _bond_sums_from_pairs(
    pos: FloatArray, pairs: Pairs, r: float
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Per robot, over its neighbours at ``0 < dist <= r`` (from the pairs within a radius
    >= r): their number n_i and the real and imaginary parts of Σ_j exp(6i·θ_ij)."""
    i, j, dist = _subset(pairs, r)
    apart = dist > 0
    i, j, dist = i[apart], j[apart], dist[apart]
    d = pos[j] - pos[i]
    u = (d[:, 0] + 1j * d[:, 1]) / dist  # exp(iθ_ij)
    u2 = u * u
    z = u2 * u2 * u2  # exp(6iθ_ij) = exp(6iθ_ji): one value serves both robots of the pair
    n = len(pos)
    count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    re = np.bincount(i, z.real, minlength=n) + np.bincount(j, z.real, minlength=n)
    im = np.bincount(i, z.imag, minlength=n) + np.bincount(j, z.imag, minlength=n)
    return count.astype(np.intp), np.asarray(re, np.float64), np.asarray(im, np.float64)


def _hexatic_from_pairs(pos: FloatArray, pairs: Pairs, r: float) -> FloatArray:
    """``hexatic_per_robot`` from the pairs within a radius >= r."""
    count, re, im = _bond_sums_from_pairs(pos, pairs, r)
    out = np.full(len(pos), np.nan)
    ok = count >= _HEXATIC_MIN_NEIGHBORS
    # |mean| <= 1 exactly; clip the rounding of a perfect lattice (1 + 1e-16).
    out[ok] = np.minimum(np.hypot(re[ok], im[ok]) / count[ok], 1.0)
    return out


# ---- the ψ6 family: local, over the six nearest, global ---------------------------------------
Psi6Neighbors = Literal["radius", "six_nearest"]
PSI6_NEAREST = 6
"""The number of nearest robots of ``psi6_per_robot(..., neighbors="six_nearest")``."""


def psi6_per_robot(
    positions: ArrayLike,
    d_u: float = 1.0,
    *,
    neighbors: Psi6Neighbors = "radius",
    radius_factor: float = 1.2,
) -> NDArray[np.complex128]:
    """Per-robot complex bond-orientational order ψ6_i = (1/n_i) Σ_j exp(6i·θ_ij).

    Definition: θ_ij is the angle of ``p_j − p_i`` from the world's x axis; j runs over
    robot i's neighbours, n_i of them:

    - ``neighbors="radius"`` (default): the robots j ≠ i with ``0 < dist <=
      radius_factor·d_u`` (the neighbours of ``hexatic_per_robot``, whose value is
      ``|ψ6_i|``, the same sums);
    - ``neighbors="six_nearest"``: the ``PSI6_NEAREST`` = 6 nearest other robots, however
      far (fewer if N ≤ 6; ties in distance in the k-d tree's order), less any at distance
      0 (no direction). ``d_u`` and ``radius_factor`` are not used.

    ψ6_i is NaN (NaN + NaN·i) for a robot with n_i < 3, as in ``hexatic_per_robot``. Its
    modulus is in [0, 1] and does not depend on the axis; its phase 6·(the lattice's
    orientation) does, which is what the global order ``psi6_global`` compares between
    robots. Known answers: modulus 1 for an interior robot of a triangular lattice at
    spacing d_u, either way (its bonds are multiples of 60° apart); an edge robot of a
    perfect hexagonal patch keeps 1 with the radius (its bonds within 1.2·d_u are lattice
    bonds) but has 1/3 with the six nearest (4 bonds at d_u and 2 at √3·d_u, 30° off the
    lattice: (4 − 2)/6; a corner, 3 at d_u, 2 at √3·d_u and 1 at 2·d_u: (3 − 2 + 1)/6).
    An interior robot of a square lattice has 0 with the radius (4 bonds 90° apart:
    e^{6iθ} = 1, −1, 1, −1) and 0 or 1/3 with the six nearest (those 4 and 2 of the 4
    diagonal ones, tied in distance: e^{6iθ} = ∓i, which cancel or not by the tie order).

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance, > 0 (for the radius).
        neighbors: ``"radius"`` or ``"six_nearest"``.
        radius_factor: the neighbour radius in units of d_u, > 0 (for the radius).

    Returns:
        ``(N,)`` complex128, NaN where undefined.
    """
    pos = _as_positions(positions)
    if neighbors == "radius":
        r = _hexatic_radius(d_u, radius_factor)
        return _psi6_radius(pos, pair_distances_within(pos, r), r)
    if neighbors == "six_nearest":
        return _psi6_six_nearest(pos)
    raise ValueError(f"neighbors must be 'radius' or 'six_nearest', got {neighbors!r}")


def _psi6_from_sums(count: IntArray, re: FloatArray, im: FloatArray) -> NDArray[np.complex128]:
    out = np.full(len(count), complex(math.nan, math.nan))
    ok = count >= _HEXATIC_MIN_NEIGHBORS
    out[ok] = (re[ok] + 1j * im[ok]) / count[ok]
    return out


def _psi6_radius(pos: FloatArray, pairs: Pairs, r: float) -> NDArray[np.complex128]:
    """``psi6_per_robot(neighbors="radius")`` from the pairs within a radius >= r."""
    return _psi6_from_sums(*_bond_sums_from_pairs(pos, pairs, r))


def _psi6_six_nearest(pos: FloatArray) -> NDArray[np.complex128]:
    """``psi6_per_robot(neighbors="six_nearest")``: one k-d tree query of the 7 nearest."""
    n = len(pos)
    if n < 2:
        return np.full(n, complex(math.nan, math.nan))
    everyone = np.arange(n, dtype=np.intp)
    idx, dist = _k_nearest_others(cKDTree(pos), pos, everyone, PSI6_NEAREST, math.inf)
    ok = (idx >= 0) & (dist > 0)
    rows, cols = np.nonzero(ok)
    d = pos[idx[rows, cols]] - pos[rows]
    u = (d[:, 0] + 1j * d[:, 1]) / dist[rows, cols]  # exp(iθ_ij) of the valid slots only
    u2 = u * u
    z = np.zeros(ok.shape, dtype=np.complex128)
    z[rows, cols] = u2 * u2 * u2
    count = np.count_nonzero(ok, axis=1).astype(np.intp)
    return _psi6_from_sums(count, z.real.sum(axis=1), z.imag.sum(axis=1))


def psi6_mean_modulus(psi: ArrayLike) -> float:
    """The mean of |ψ6_i| over the robots where ψ6_i is defined; NaN if none is."""
    z = np.asarray(psi, dtype=np.complex128).reshape(-1)
    # |mean| <= 1 exactly; clip the rounding of a perfect lattice (1 + 1e-16).
    return _nanmean(np.minimum(np.abs(z), 1.0))


def psi6_global_modulus(psi: ArrayLike) -> float:
    """|⟨ψ6⟩|: the modulus of the mean of the complex ψ6_i over the robots where it is
    defined; NaN if none is. In [0, 1]; 1 only when every robot has |ψ6_i| = 1 with one
    common phase (one lattice orientation across the swarm)."""
    z = np.asarray(psi, dtype=np.complex128).reshape(-1)
    z = z[np.isfinite(z)]
    return float(min(abs(z.mean()), 1.0)) if z.size else math.nan


def psi6_local(positions: ArrayLike, d_u: float = 1.0, radius_factor: float = 1.2) -> float:
    """ψ6 over the neighbours within ``radius_factor·d_u``: the mean of |ψ6_i| of
    ``psi6_per_robot(neighbors="radius")`` over the robots with >= 3 of them. It is
    ``hexatic_order`` (the same number, bit for bit: the same sums), under the ψ6 family's
    name; ``summary`` gives it as both ``hexatic_order`` and ``psi6_local``."""
    return hexatic_order(positions, d_u, radius_factor)


def psi6_six_nearest(positions: ArrayLike) -> float:
    """ψ6 over each robot's six nearest robots: the mean of |ψ6_i| of
    ``psi6_per_robot(neighbors="six_nearest")`` over the robots where it is defined (N >=
    4; NaN below). 1 for the interior of a triangular lattice; an edge robot scores 1/3
    (its six nearest reach into the second shell), so a perfect hexagonal patch of 91
    robots scores (61 + 30/3)/91 = 0.780, its 61 interior robots 1 each: a finite patch
    cannot reach 1. About 0.37 for a uniform random gas, 0.14 for a 10 × 10 square
    lattice."""
    return psi6_mean_modulus(psi6_per_robot(positions, neighbors="six_nearest"))


def psi6_global(positions: ArrayLike) -> float:
    """The global bond-orientational order |⟨ψ6⟩|: ``psi6_global_modulus`` of
    ``psi6_per_robot(neighbors="six_nearest")``, the modulus of the mean over robots of the
    complex ψ6_i over the six nearest. 1 for a perfect triangular lattice at any rotation
    (a rotation by α multiplies every ψ6_i by e^{6iα}) over its interior robots; over a
    whole finite patch it is lowered by the edge robots as ``psi6_six_nearest`` is (a perfect
    91-robot hexagon: 0.780 at any rotation). Small for a random gas (about 1/√N: 0.06 at
    N = 100) and for patches of lattice at different orientations (their phases cancel)."""
    return psi6_global_modulus(psi6_per_robot(positions, neighbors="six_nearest"))


# ---- close pairs -----------------------------------------------------------------------------
def close_pairs(positions: ArrayLike, safety_distance: float) -> int:
    """Number of pairs of robots closer than the safety distance.

    Definition: the number of unordered pairs (i, j), i < j, with ``dist(p_i, p_j) <
    safety_distance`` (strictly, with no float slack: the test of the reward's safety term,
    which penalises a robot whose nearest robot is closer than ``FlockingParams.
    safety_distance``, 0.5·d_u by default). A pair exactly at the safety distance is not
    close.

    Args:
        positions: ``(N, 2)`` robot positions.
        safety_distance: the bound, > 0.

    Returns:
        An int in 0 .. N(N−1)/2.
    """
    pos = _as_positions(positions)
    sd = _positive(safety_distance, "safety_distance")
    return _close_from_pairs(pair_distances_within(pos, sd), sd)


def _close_from_pairs(pairs: Pairs, sd: float) -> int:
    """``close_pairs`` from the pairs within a radius >= sd."""
    return int(np.count_nonzero(pairs[2] < sd))


def neighbor_histogram(counts: ArrayLike, max_k: int = 6) -> IntArray:
    """Histogram of per-robot neighbour counts (the curves of paper Figs. 8 and 11).

    Definition: entry k (k = 0 .. max_k) is the number of robots with exactly k neighbours
    at d_u, except the last entry, which counts every robot with max_k *or more* (counts
    above max_k are clipped into max_k). The entries sum to N.

    Args:
        counts: ``(N,)`` non-negative ints, e.g. from ``neighbors_at_du``.
        max_k: the last bin, >= 0 (6: a hexagon is full).

    Returns:
        ``(max_k + 1,)`` int array.
    """
    c = np.asarray(counts).reshape(-1)
    if c.size and (np.any(c < 0) or not np.all(np.mod(c, 1) == 0)):
        raise ValueError("counts must be non-negative integers")
    if isinstance(max_k, bool) or int(max_k) != max_k or max_k < 0:
        raise ValueError(f"max_k must be an int >= 0, got {max_k!r}")
    clipped = np.minimum(c.astype(np.intp), int(max_k))
    return np.bincount(clipped, minlength=int(max_k) + 1).astype(np.intp)


# ---- Distance Matrix and Lyapunov terms (paper eqs. 1, 5, 7) --------------------------------
def triangle_errors(
    positions: ArrayLike,
    sensing_radius: float,
    d_u: float = 1.0,
    *,
    second_neighbor: SecondNeighbor = "shortest_path",
) -> FloatArray:
    """Per-robot Distance-Matrix error of its triangle T_i (paper eq. 1).

    Definition: T_i = {p_i, p_s1, p_s2}, where s1 is the robot nearest to i within SB
    (``dist <= sensing_radius``) and s2 (default ``second_neighbor="shortest_path"``) the
    robot within SB (≠ s1) minimising ``dist(p_s1, p_s2) + dist(p_s2, p_i)``, the paper's
    rule for s2 (§4.1, Fig. 4(b)); nearer robot on ties. The error is the sum over the three
    pairs (m, n) of T_i of ``(dist(p_m, p_n) - d_u)^2``, i.e. the sum of the upper triangle
    of D_i (eq. 1). NaN for a robot with fewer than two robots within SB.

    Why not simply the two nearest robots (``second_neighbor="nearest"``, kept as an
    option): on a perfect triangular lattice six robots tie at d_u and the two nearest may
    lie 120° or 180° apart, scoring (√3-1)² or 1 instead of 0 (mean 0.12 on a perfect
    30×30 lattice; the value depends on how the k-d tree breaks the ties), so that reading
    cannot tell a perfect lattice from a poor one (tests/test_metrics.py).

    Args:
        positions: ``(N, 2)`` robot positions.
        sensing_radius: SB, > 0.
        d_u: the uniform distance, > 0.
        second_neighbor: ``"shortest_path"`` (default) or ``"nearest"``.

    Returns:
        ``(N,)`` float, NaN where undefined.
    """
    pos = _as_positions(positions)
    sb = _positive(sensing_radius, "sensing_radius")
    du = _positive(d_u, "d_u")
    s1, s2 = _triangle_neighbors(pos, sb, second_neighbor)
    out = np.full(len(pos), np.nan)
    ok = s1 >= 0
    p, a, b = pos[ok], pos[s1[ok]], pos[s2[ok]]
    out[ok] = (_norm(a - p) - du) ** 2 + (_norm(b - p) - du) ** 2 + (_norm(b - a) - du) ** 2
    return out


def _nanmean(values: FloatArray) -> float:
    """Mean over the finite entries; NaN (without a warning) if there are none."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else math.nan


def distance_matrix_error(
    positions: ArrayLike,
    sensing_radius: float,
    d_u: float = 1.0,
    *,
    second_neighbor: SecondNeighbor = "shortest_path",
) -> float:
    """Swarm Distance-Matrix error: mean of ``triangle_errors`` over defined robots.

    Definition: the mean of the per-robot triangle error (eq. 1, see ``triangle_errors``)
    over the robots that have at least two robots within SB; robots with fewer are left out.
    NaN if no robot has two. 0 exactly when every such robot's T_i is equilateral of side d_u.

    Args:
        positions: ``(N, 2)`` robot positions.
        sensing_radius: SB, > 0.
        d_u: the uniform distance, > 0.
        second_neighbor: how s2 is chosen, as in ``triangle_errors``.

    Returns:
        A float (NaN if undefined).
    """
    return _nanmean(
        triangle_errors(positions, sensing_radius, d_u, second_neighbor=second_neighbor)
    )


def lyapunov_terms(
    positions: ArrayLike,
    sensing_radius: float,
    d_u: float = 1.0,
    *,
    second_neighbor: SecondNeighbor = "shortest_path",
) -> dict[str, FloatArray]:
    """Per-robot Lyapunov functions of the local interaction (eq. 5) and maintenance (eq. 7).

    Definition, on the triangle T_i = {p_i, p_s1, p_s2} of ``triangle_errors``:

    - ``d_i = dist(p_i, p_ct)``, p_ct the centroid of T_i; ``d_r = d_u/√3`` (§3);
    - ``α_i`` the interior angle ∠p_s1 p_i p_s2 at p_i, in [0°, 180°];
    - ``f_l = ½(d_i − d_r)² + ½(60° − α_i)²`` with α_i **in degrees**, as eq. 5 is written
      (so the angle term dominates: a 1° error weighs as much as a 1 d_u distance error);
    - ``f_l_rad``: the same with α_i and 60° in radians (π/3), units that match d;
    - ``f_m = triangle error + f_l`` (eq. 7, with the degree f_l).

    Every array is NaN for a robot with fewer than two robots within SB. All are 0 on an
    equilateral triangle of side d_u.

    Args:
        positions: ``(N, 2)`` robot positions.
        sensing_radius: SB, > 0.
        d_u: the uniform distance, > 0.
        second_neighbor: how s2 is chosen, as in ``triangle_errors``.

    Returns:
        Dict of ``(N,)`` float arrays: ``"d_i"``, ``"alpha_deg"``, ``"triangle_error"``,
        ``"f_l"``, ``"f_l_rad"``, ``"f_m"``.
    """
    pos = _as_positions(positions)
    sb = _positive(sensing_radius, "sensing_radius")
    du = _positive(d_u, "d_u")
    s1, s2 = _triangle_neighbors(pos, sb, second_neighbor)
    n = len(pos)
    out = {
        key: np.full(n, np.nan)
        for key in ("d_i", "alpha_deg", "triangle_error", "f_l", "f_l_rad", "f_m")
    }
    ok = s1 >= 0
    p, a, b = pos[ok], pos[s1[ok]], pos[s2[ok]]
    u, v = a - p, b - p
    d_r = du / math.sqrt(3.0)
    d_i = _norm((p + a + b) / 3.0 - p)
    # atan2(|u×v|, u·v) is accurate at every angle (arccos of a cosine is not near 0°/180°);
    # a coincident neighbour gives atan2(0, 0) = 0, which is finite.
    alpha = np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), np.einsum("ij,ij->i", u, v))
    tri = (_norm(u) - du) ** 2 + (_norm(v) - du) ** 2 + (_norm(b - a) - du) ** 2
    f_l = 0.5 * (d_i - d_r) ** 2 + 0.5 * (60.0 - np.degrees(alpha)) ** 2
    out["d_i"][ok] = d_i
    out["alpha_deg"][ok] = np.degrees(alpha)
    out["triangle_error"][ok] = tri
    out["f_l"][ok] = f_l
    out["f_l_rad"][ok] = 0.5 * (d_i - d_r) ** 2 + 0.5 * (math.pi / 3.0 - alpha) ** 2
    out["f_m"][ok] = tri + f_l
    return out


# ---- lattice links and swarms ----------------------------------------------------------------
def _default_link_distance(d_u: float) -> float:
    """(1+√3)/2·d_u: midway between d_u and the next lattice distance √3·d_u."""
    return 0.5 * (1.0 + math.sqrt(3.0)) * d_u


def link_length_error(
    positions: ArrayLike, d_u: float = 1.0, link_distance: float | None = None
) -> float:
    """Mean relative error of the lattice links' lengths.

    Definition: over all unordered pairs with ``dist <= link_distance`` (the lattice links;
    default ``(1+√3)/2·d_u``, midway between d_u and the next lattice distance √3·d_u), the
    mean of ``|dist − d_u| / d_u``. NaN if there is no link. 0 for a perfect lattice (or a
    line) at spacing d_u.

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance, > 0.
        link_distance: the link bound, > 0; None for the default.

    Returns:
        A float (NaN if undefined).
    """
    du = _positive(d_u, "d_u")
    link = _default_link_distance(du) if link_distance is None else link_distance
    return _link_error(pair_distances_within(positions, _positive(link, "link_distance")), du)


def _link_error(links: Pairs, du: float) -> float:
    """``link_length_error`` of the links (the pairs within the link distance)."""
    dist = links[2]
    return float(np.mean(np.abs(dist - du)) / du) if dist.size else math.nan


def swarm_labels(positions: ArrayLike, link_distance: float) -> tuple[int, IntArray]:
    """Swarms: the connected components of the link graph.

    Definition: robots i and j are linked when ``dist(p_i, p_j) <= link_distance``; a swarm
    is a connected component of that graph (so a chain of links joins two robots however far
    apart). An isolated robot is a swarm of one. Labels are 0 .. n_components − 1, numbered
    in order of each swarm's lowest robot index (robot 0 is always in swarm 0).

    Args:
        positions: ``(N, 2)`` robot positions.
        link_distance: the link bound, > 0 (e.g. ``FlockingParams.link_distance``).

    Returns:
        ``(n_components, labels (N,))``.
    """
    pos = _as_positions(positions)
    return _labels(len(pos), pair_distances_within(pos, link_distance))


def _labels(n: int, links: Pairs) -> tuple[int, IntArray]:
    """``swarm_labels`` of N robots from their links (the pairs within the link distance)."""
    if n == 0:
        return 0, np.zeros(0, dtype=np.intp)
    i, j, _ = links
    graph = coo_matrix((np.ones(len(i), dtype=np.int8), (i, j)), shape=(n, n)).tocsr()
    count, labels = connected_components(graph, directed=False)
    return int(count), np.asarray(labels, dtype=np.intp)


def n_components(positions: ArrayLike, link_distance: float) -> int:
    """Number of swarms: the number of connected components of ``swarm_labels``."""
    return swarm_labels(positions, link_distance)[0]


# A swarm whose smaller principal variance is at most this fraction of its larger one is
# collinear (aspect ratio inf): the float rounding of the covariance of collinear points is
# ~1e-16 of its larger variance, far below, while a ratio of axes up to 1e6 stays finite.
_COLLINEAR_VARIANCE_RATIO = 1e-12


def swarm_aspect_ratios(positions: ArrayLike, link_distance: float) -> FloatArray:
    """Aspect ratio of each swarm: the ratio of its principal axes.

    Definition: for swarm k of ``swarm_labels`` (same link distance, same labels), with
    ``C_k`` the 2×2 covariance of its robots' positions and ``λ_max >= λ_min`` its
    eigenvalues, the ratio ``sqrt(λ_max / λ_min)`` (the ratio of the standard deviations
    along the principal axes; any normalisation of C_k cancels). 1 for a swarm of one robot
    (or of robots all at one point: no extent) and for a swarm as spread along every axis
    (a disc, a regular polygon, a square patch); ``inf`` for a swarm of 2 robots or of
    collinear robots (``λ_min <= 1e-12·λ_max``, i.e. any ratio above 10^6). For a
    rectangular patch of a × b robots at spacing d, ``sqrt((a² − 1)/(b² − 1))``.

    Args:
        positions: ``(N, 2)`` robot positions.
        link_distance: the link bound, > 0 (e.g. ``FlockingParams.link_distance``).

    Returns:
        ``(n_components,)`` float, indexed by swarm label, each in [1, inf].
    """
    pos = _as_positions(positions)
    count, labels = _labels(len(pos), pair_distances_within(pos, link_distance))
    return _aspect_ratios(pos, count, labels)


def largest_swarm_aspect_ratio(positions: ArrayLike, link_distance: float) -> float:
    """Aspect ratio (``swarm_aspect_ratios``) of the swarm with the most robots; of the
    lowest label among swarms tied for the most (the one holding the lowest robot index).
    NaN for N = 0."""
    pos = _as_positions(positions)
    count, labels = _labels(len(pos), pair_distances_within(pos, link_distance))
    return _largest_aspect_ratio(pos, count, labels)


def _aspect_ratios(pos: FloatArray, count: int, labels: IntArray) -> FloatArray:
    """``swarm_aspect_ratios`` from the swarms' labels: sums per swarm with bincount."""
    if count == 0:
        return np.zeros(0)
    size = np.bincount(labels, minlength=count).astype(np.float64)
    mean = np.column_stack([np.bincount(labels, pos[:, k], minlength=count) / size for k in (0, 1)])
    c = pos - mean[labels]
    # Each swarm's offsets scaled by their largest magnitude, so that the sums of squares
    # neither overflow (coordinates up to 1e150) nor underflow (a tiny swarm far from others):
    # the ratio does not depend on the scale.
    scale = np.zeros(count)
    np.maximum.at(scale, labels, np.abs(c).max(axis=1))
    c = c / np.where(scale > 0, scale, 1.0)[labels, None]
    sxx = np.bincount(labels, c[:, 0] * c[:, 0], minlength=count)
    syy = np.bincount(labels, c[:, 1] * c[:, 1], minlength=count)
    sxy = np.bincount(labels, c[:, 0] * c[:, 1], minlength=count)
    half = 0.5 * (sxx + syy)
    spread = np.hypot(0.5 * (sxx - syy), sxy)
    lam_max = half + spread
    lam_min = np.maximum(half - spread, 0.0)
    out = np.full(count, np.inf)
    out[lam_max == 0] = 1.0  # one robot, or all at one point
    wide = lam_min > _COLLINEAR_VARIANCE_RATIO * lam_max
    out[wide] = np.sqrt(lam_max[wide] / lam_min[wide])
    return out


def _largest_aspect_ratio(pos: FloatArray, count: int, labels: IntArray) -> float:
    """``largest_swarm_aspect_ratio`` from the swarms' labels."""
    if count == 0:
        return math.nan
    sizes = np.bincount(labels, minlength=count)
    largest = np.flatnonzero(labels == int(np.argmax(sizes)))  # argmax: first, lowest label
    return float(_aspect_ratios(pos[largest], 1, np.zeros(len(largest), dtype=np.intp))[0])


def split_merge_events(component_counts: Sequence[int] | ArrayLike) -> tuple[int, int]:
    """Split and merge events over a time series of swarm counts.

    Definition: with c_t the number of swarms at step t, splits = Σ max(c_t − c_{t−1}, 0)
    and merges = Σ max(c_{t−1} − c_t, 0): an increase by m counts m splits, a decrease by m
    counts m merges. Net counts per step: a split and a merge in the same step cancel.
    E.g. [1, 2, 2, 3, 1] gives (2, 2).

    Args:
        component_counts: the swarm count at each step (e.g. ``n_components`` per step).

    Returns:
        ``(splits, merges)``.
    """
    c = np.asarray(component_counts, dtype=np.int64).reshape(-1)
    if c.size < 2:
        return 0, 0
    diff = np.diff(c)
    return int(diff[diff > 0].sum()), int(-diff[diff < 0].sum())


SPLIT_HOLD_STEPS = 10
"""Default ``hold`` of ``debounced_counts``: 10 steps, 1 s at dt = 0.1 s. A lattice link
near the link distance flickers in and out for a few steps as robots jostle, splitting off
and re-joining a robot or a row each time, so the raw count of a fig7 episode holds some
hundred splits that undo themselves; a separation that lasts 1 s is a group of its own."""


def _int_series(values: Sequence[int] | ArrayLike, name: str) -> NDArray[np.int64]:
    """A 1-D series of integers (ints or integer-valued floats) as int64, or ValueError."""
    if isinstance(values, range):  # a Sequence that real_array does not take as is
        values = list(values)
    arr = real_array(values)
    if arr is None:
        if np.size(values) == 0:
            return np.zeros(0, dtype=np.int64)
        raise ValueError(f"{name} must be real numbers, got {not_real(values)}")
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D series, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
        raise ValueError(f"{name} must be integers")
    if arr.size and np.max(np.abs(arr)) > 2**53:
        raise ValueError(f"{name} must lie within ±2**53")
    return arr.astype(np.int64)


def debounced_counts(
    counts: Sequence[int] | ArrayLike,
    t: Sequence[int] | ArrayLike,
    hold: int = SPLIT_HOLD_STEPS,
) -> NDArray[np.int64]:
    """The swarm count with hysteresis: a change is accepted only once it has lasted.

    Definition: ``counts[k]`` is the swarm count recorded at step ``t[k]`` (t strictly
    increasing, not necessarily every step). A *run* is a maximal stretch of consecutive
    records with the same count; a run starting at record k has, at its record m, held for
    ``t[m] − t[k] + 1`` steps (the steps t[k] .. t[m]; between records the count is taken
    to be what was last seen). The smoothed count s starts at ``s[0] = counts[0]``; at
    record m, ``s[m] = counts[m]`` if the run holding m has held for at least ``hold``
    steps by then, else ``s[m] = s[m − 1]``, the last accepted count. A change that reverts
    (or changes again) before it has held ``hold`` steps is never accepted; a run still too
    short at the end of the series is not accepted either. It is causal: s[m] depends on
    records 0 .. m only. With ``hold = 1`` every change is accepted at once: s = counts.

    Worked example, ``hold = 3``, t = 0 .. 7 (every step)::

        counts  1 2 1 1 3 3 3 3
        s       1 1 1 1 1 1 3 3

    the 2 at t = 1 lasts one step and is ignored; the 3 starting at t = 4 has held three
    steps at t = 6 and is accepted there. With records every 2 steps, t = 0, 2, 4, 6 and
    counts 1, 3, 3, 3, the 3 has held 1 step at t = 2, 3 steps at t = 4: s = 1, 1, 3, 3.

    Args:
        counts: the swarm count at each record (e.g. ``EpisodeRecord.n_components``), ints
            >= 0.
        t: the step of each record, strictly increasing ints, as long as ``counts``.
        hold: the steps a new count must last to be accepted, an int >= 1 (default
            ``SPLIT_HOLD_STEPS``).

    Returns:
        ``(len(counts),)`` int64, the smoothed count.
    """
    c = _int_series(counts, "counts")
    steps = _int_series(t, "t")
    h = as_int("hold", hold, ge=1, hint="steps a new swarm count must last")
    if c.shape != steps.shape:
        raise ValueError(f"counts and t must have the same length, got {c.size} and {steps.size}")
    if c.size and np.min(c) < 0:
        raise ValueError("counts must be >= 0")
    if np.any(np.diff(steps) <= 0):
        raise ValueError("t must be strictly increasing")
    if c.size == 0:
        return c
    index = np.arange(c.size)
    # The first record of the run that holds each record.
    start = np.maximum.accumulate(np.where(np.r_[True, c[1:] != c[:-1]], index, 0))
    accepted = steps - steps[start] + 1 >= h
    # The last accepted record; before any, record 0 (s[0] = counts[0]).
    last = np.maximum.accumulate(np.where(accepted, index, 0))
    return c[last]


def split_merge_events_debounced(
    counts: Sequence[int] | ArrayLike,
    t: Sequence[int] | ArrayLike,
    hold: int = SPLIT_HOLD_STEPS,
) -> tuple[int, int]:
    """Split and merge events that last: ``split_merge_events`` of ``debounced_counts(counts,
    t, hold)``. A change of the count that reverts within ``hold`` steps (link flicker)
    counts neither a split nor a merge; one that lasts counts once, by its size, when it
    is accepted. ``hold = 1`` gives ``split_merge_events(counts)``. E.g. counts [1, 2, 1, 1,
    3, 3, 3, 3] at t = 0 .. 7 give (3, 1) raw and (2, 0) with hold = 3.

    Returns:
        ``(splits, merges)``.
    """
    return split_merge_events(debounced_counts(counts, t, hold))


def min_pair_distance(positions: ArrayLike) -> float:
    """Smallest distance between any two robots; ``inf`` for N < 2 (0 if two coincide)."""
    pos = _as_positions(positions)
    if len(pos) < 2:
        return math.inf
    dist, _ = cKDTree(pos).query(pos, k=2)
    return float(np.min(dist[:, 1]))


# ---- the field's standard measures of a flock (Olfati-Saber 2006) ---------------------------
INTERACTION_RANGE_DU = 1.2
"""Default interaction range r of ``deviation_energy`` and ``relative_connectivity``, in
units of d_u: Olfati-Saber's r = κ·d with κ = 1.2, the ratio of his simulations (2006). It
holds a lattice's six neighbours at d_u with 20 % slack and leaves out the next lattice
distance, √3·d_u; docs/metrics.md gives the measurements behind the choice."""


def _interaction_range(du: float, interaction_range: float | None) -> float:
    r = INTERACTION_RANGE_DU * du if interaction_range is None else interaction_range
    return _positive(r, "interaction_range")


def deviation_energy(
    positions: ArrayLike, d_u: float = 1.0, interaction_range: float | None = None
) -> float:
    """Olfati-Saber's normalised deviation energy: how far the proximity graph's edges are
    from the lattice distance d_u.

    Definition: the proximity graph links the robots with ``dist <= r``, r the
    ``interaction_range`` (default ``INTERACTION_RANGE_DU·d_u`` = 1.2·d_u; float slack
    ``1e-9·r``). With E its *ordered* pairs (each link counted both ways, as in
    Olfati-Saber 2006, so |E| = 2m for m links),

        Ẽ = E(q) / d_u²,   E(q) = 1/(|E| + 1) · Σ_{(i,j)∈E} (dist(p_i, p_j) − d_u)²,

    i.e. ``2·Σ_links (dist − d_u)² / ((2m + 1)·d_u²)``: nearly the mean squared relative
    error of the links. 0 for a perfect triangular lattice or a line at spacing d_u;
    ``(s − 1)²·2m/(2m + 1)`` for one scaled by s (while its m links stay within r); NaN
    when no pair is within r (N < 2, or a swarm spread thinner than r): the formula gives
    0/(0 + 1) = 0 there, which would score robots with no lattice at all as a perfect one
    (read it with ``relative_connectivity``). Olfati-Saber links
    ``dist < r`` (strictly); a pair exactly at r is a link here, as everywhere in this
    module.

    Args:
        positions: ``(N, 2)`` robot positions.
        d_u: the uniform distance (Olfati-Saber's d), > 0.
        interaction_range: r, > 0; None for ``INTERACTION_RANGE_DU·d_u``.

    Returns:
        A float >= 0, or NaN without a link.
    """
    pos = _as_positions(positions)
    du = _positive(d_u, "d_u")
    r = _interaction_range(du, interaction_range)
    return _deviation_from_pairs(pair_distances_within(pos, r), du)


def _deviation_from_pairs(pairs: Pairs, du: float) -> float:
    """``deviation_energy`` of the links (the pairs within the interaction range)."""
    rel = (pairs[2] - du) / du
    if rel.size == 0:
        return math.nan  # no link: no lattice to score (the formula's 0 would be the best)
    # Each link is two ordered pairs of Olfati-Saber's E(q): 2·Σ over links, |E| = 2m.
    return float(2.0 * np.sum(rel * rel) / (2 * rel.size + 1))


def relative_connectivity(positions: ArrayLike, interaction_range: float) -> float:
    """Olfati-Saber's relative connectivity: rank of the proximity graph's Laplacian over
    N − 1.

    Definition: the proximity graph links the robots with ``dist <= interaction_range``
    (float slack ``1e-9`` of it); L = D − A is its Laplacian. ``rank(L) / (N − 1)``, where
    ``rank(L) = N − c`` with c the number of connected components (each component adds
    one zero eigenvalue), so it is computed from the components, without L. 1 exactly when
    the graph is connected, ``(N − c)/(N − 1)`` for c components (0 when no robot has a
    link). NaN for N < 2 (0/0).

    Args:
        positions: ``(N, 2)`` robot positions.
        interaction_range: r, > 0 (``summary`` uses ``INTERACTION_RANGE_DU·d_u``).

    Returns:
        A float in [0, 1], or NaN.
    """
    pos = _as_positions(positions)
    r = _positive(interaction_range, "interaction_range")
    return _connectivity(len(pos), pair_distances_within(pos, r))


def _connectivity(n: int, pairs: Pairs) -> float:
    """``relative_connectivity`` of N robots from their links."""
    if n < 2:
        return math.nan
    count, _ = _labels(n, pairs)
    return (n - count) / (n - 1)


def cohesion_radius(positions: ArrayLike) -> float:
    """Radius of the smallest disc about the centroid that holds the swarm.

    Definition: ``max_i dist(p_i, p̄)``, p̄ the mean of the positions: the R of
    Olfati-Saber's cohesion (every robot within R of the centre of mass). In world units;
    0 for one robot, NaN for N = 0. It grows with N (about 0.53·√N·d_u for a round
    lattice patch at spacing d_u), so compare it across policies at the same N.

    Args:
        positions: ``(N, 2)`` robot positions.

    Returns:
        A float >= 0, or NaN.
    """
    pos = _as_positions(positions)
    if len(pos) == 0:
        return math.nan
    return float(np.max(_norm(pos - pos.mean(axis=0))))


# ---- motion and goal --------------------------------------------------------------------------
def order_parameter(displacements: ArrayLike) -> float:
    """Polarisation of the swarm's motion (Vicsek order parameter).

    Definition: ``|mean_i (Δp_i / |Δp_i|)|`` over the robots that moved (``|Δp_i| >
    1e-12``); robots that did not move are left out. 1 when all movers head the same way,
    near 0 for random headings. NaN if no robot moved.

    Args:
        displacements: ``(N, 2)`` per-robot displacement over one step (or any interval).

    Returns:
        A float in [0, 1], or NaN.
    """
    disp = _as_positions(displacements, "displacements")
    length = _norm(disp)
    moved = length > _MIN_DISPLACEMENT
    if not np.any(moved):
        return math.nan
    unit = disp[moved] / length[moved, None]
    return float(min(1.0, float(_norm(unit.mean(axis=0)))))


def velocity_mismatch(displacements: ArrayLike, max_step: float = 1.0) -> float:
    """Velocity mismatch: the spread of the robots' velocities about the swarm's mean.

    Definition: with Δp_i the displacement of robot i over one step and Δp̄ their mean,
    ``mean_i |Δp_i − Δp̄|² / max_step²``. It is Olfati-Saber's velocity mismatch, the
    kinetic energy of the velocities relative to the mean, ``K = ½ Σ_i |v_i − v̄|²``,
    taken per robot, doubled and measured in units of the top speed (``2K / (N·v_max²)``
    with v = Δp/dt, v_max = max_step/dt), so that it is in [0, 1] when every
    ``|Δp_i| <= max_step``. 0 when every robot moves alike (or none moves), 1 when half
    move at top speed one way and half the other way; robots that did not move count
    (unlike ``order_parameter``). 0 for one robot, NaN for N = 0.

    Args:
        displacements: ``(N, 2)`` per-robot displacement over one step.
        max_step: the motion bound per step (``FlockingParams.max_step``), > 0.

    Returns:
        A float >= 0, or NaN.
    """
    disp = _as_positions(displacements, "displacements")
    step = _positive(max_step, "max_step")
    if len(disp) == 0:
        return math.nan
    dev = (disp - disp.mean(axis=0)) / step
    return float(np.mean(np.einsum("ij,ij->i", dev, dev)))


def goal_progress(positions: ArrayLike, start_positions: ArrayLike, goal_dir: ArrayLike) -> float:
    """Mean progress along the goal direction.

    Definition: ``mean_i ((p_i − p0_i) · G)`` with G the unit goal direction (``goal_dir``
    is normalised here), p0 the start positions. In world units; negative if the swarm fell
    back. NaN for N = 0.
    """
    pos = _as_positions(positions)
    start = _as_positions(start_positions, "start_positions")
    if start.shape != pos.shape:
        raise ValueError(f"start_positions shape {start.shape} != positions shape {pos.shape}")
    if len(pos) == 0:
        return math.nan
    return float(np.mean((pos - start) @ _unit(goal_dir)))


def arrival_fraction(positions: ArrayLike, goal_dir: ArrayLike, goal_offset: float) -> float:
    """Fraction of robots past the goal line.

    Definition: the goal line is ``{x : x · G = goal_offset}`` (G the unit goal direction,
    world frame); the fraction of robots with ``p_i · G >= goal_offset``. NaN for N = 0.
    """
    pos = _as_positions(positions)
    if len(pos) == 0:
        return math.nan
    return float(np.mean(pos @ _unit(goal_dir) >= float(goal_offset)))


# ---- obstacles --------------------------------------------------------------------------------
def _obstacle_geometries(polygons: Sequence[ArrayLike]) -> NDArray[np.object_]:
    """The obstacles as shapely geometries, one per polygon (validated).

    A polygon of three or more vertices is a shapely Polygon (closed implicitly; an
    explicitly closed ring is accepted as is); one of one or two vertices is the point or
    segment it reduces to, as its boundary does.
    """
    geoms = np.empty(len(polygons), dtype=object)
    for k, polygon in enumerate(polygons):  # a handful of obstacles, not robots
        v = _as_positions(polygon, "each polygon")
        if len(v) < 1:
            raise ValueError("each polygon must have at least one vertex")
        if len(v) > 1 and np.array_equal(v[0], v[-1]):
            v = v[:-1]  # explicitly closed ring: drop the repeated vertex
        if len(v) >= 3:
            geoms[k] = shapely.polygons(v)
        elif len(v) == 2:
            geoms[k] = shapely.linestrings(v)
        else:
            geoms[k] = shapely.points(v[0])
    return geoms


def _box_gaps(pos: FloatArray, bounds: FloatArray) -> FloatArray:
    """``(N, P)`` distances from each robot to each of P bounding boxes ``(xmin, ymin, xmax,
    ymax)``: a lower bound on the distance to what the box holds (0 inside the box)."""
    box = bounds.reshape(-1, 2, 2)  # (P, [min, max], [x, y])
    lo, hi = box[None, :, 0, :], box[None, :, 1, :]
    gap = np.maximum(np.maximum(lo - pos[:, None, :], pos[:, None, :] - hi), 0.0)
    return _norm(gap)


def obstacle_distances(positions: ArrayLike, polygons: Sequence[ArrayLike]) -> FloatArray:
    """Per-robot clearance: distance from each robot to the nearest obstacle.

    Definition: for robot i, the minimum over polygons of the distance from p_i to the
    polygon's boundary, or 0 if p_i is inside (or on) a polygon; ``inf`` if there are no
    polygons. Polygons are (M, 2) vertex arrays, closed implicitly (last vertex joins the
    first), simple (non-self-intersecting) and in either orientation. Computed by shapely
    (GEOS), one robot-polygon pair per distance.
    """
    pos = _as_positions(positions)
    geoms = _obstacle_geometries(polygons)
    if len(geoms) == 0 or len(pos) == 0:
        return np.full(len(pos), np.inf)
    dist = shapely.distance(shapely.points(pos)[:, None], geoms[None, :])
    return np.asarray(dist.min(axis=1), dtype=np.float64)


def obstacle_clearance(positions: ArrayLike, polygons: Sequence[ArrayLike]) -> float:
    """Minimum clearance of the swarm: the smallest robot-to-obstacle distance.

    Definition: ``min_i`` of ``obstacle_distances`` — the minimum over robots and polygons of
    the distance from a robot to a polygon's boundary; 0 if any robot is inside (or on) a
    polygon; ``inf`` if there are no polygons (or no robots). Equal to
    ``obstacle_distances(...).min()`` bit for bit.

    Robot-polygon pairs are culled by bounding box: the distance to a polygon's bounding box
    is a lower bound on the distance to the polygon, so once the robot nearest to each box
    has given an upper bound on the minimum, only the pairs whose box distance is within it
    are measured (usually the few robots at the swarm's front).
    """
    pos = _as_positions(positions)
    geoms = _obstacle_geometries(polygons)
    if len(geoms) == 0 or len(pos) == 0:
        return math.inf
    bounds = np.asarray(shapely.bounds(geoms), dtype=np.float64)
    lower = _box_gaps(pos, bounds)  # (N, P)
    # Upper bound: the distance of the robot nearest to each polygon's box.
    nearest = np.argmin(lower, axis=0)
    best = float(shapely.distance(shapely.points(pos[nearest]), geoms).min())
    if best == 0.0:
        return 0.0
    # Both bounds carry rounding errors of the coordinates' scale: keep a margin, so that a
    # pair whose computed distance ties the minimum is never culled.
    scale = max(float(np.abs(pos).max()), float(np.abs(bounds).max()))
    rows, cols = np.nonzero(lower <= best + _REL_SLACK * (best + scale))
    return min(best, float(shapely.distance(shapely.points(pos[rows]), geoms[cols]).min()))


# ---- everything for one state -----------------------------------------------------------------
def summary(
    positions: ArrayLike,
    *,
    d_u: float = 1.0,
    sensing_radius: float | None = None,
    tolerance: float = 0.1,
    link_distance: float | None = None,
    safety_distance: float | None = None,
    polygons: Sequence[ArrayLike] = (),
    start_positions: ArrayLike | None = None,
    goal_dir: ArrayLike | None = None,
    goal_offset: float | None = None,
    interaction_range: float | None = None,
) -> dict[str, Any]:
    """All per-state metrics in one JSON-friendly dict (plain ints, floats and lists).

    Keys (each as defined by the function named):

    - ``n_robots``: N;
    - ``neighbors_at_du``: list of per-robot counts (``neighbors_at_du`` with ``tolerance``);
    - ``neighbor_histogram``: list of max_k + 1 = 7 bins (``neighbor_histogram``);
    - ``mean_neighbors_at_du``: mean of those counts (NaN for N = 0);
    - ``six_neighbors``: ``six_neighbor_count`` (robots with exactly 6 at d_u);
    - ``hexatic_order``: ``hexatic_order`` (mean ψ6 over robots with >= 3 robots within
      1.2·d_u; NaN if none);
    - ``psi6_local``: ``psi6_local``, the same number as ``hexatic_order`` (ψ6 over the
      neighbours within 1.2·d_u), under the ψ6 family's name;
    - ``psi6_six_nearest``: ``psi6_six_nearest`` (mean |ψ6_i| over each robot's six nearest);
    - ``psi6_global``: ``psi6_global`` (|⟨ψ6⟩| over the six nearest);
    - ``distance_matrix_error``: ``distance_matrix_error`` (s1 nearest, s2 on the shortest
      path, within SB);
    - ``link_length_error``: ``link_length_error`` with ``link_distance``;
    - ``n_components``: ``n_components`` with ``link_distance``;
    - ``largest_swarm_aspect_ratio``: ``largest_swarm_aspect_ratio`` with ``link_distance``
      (inf for a largest swarm of 2 or collinear robots, NaN for N = 0);
    - ``min_pair_distance``: ``min_pair_distance``;
    - ``close_pairs``: ``close_pairs`` with ``safety_distance``;
    - ``min_obstacle_clearance``: ``obstacle_clearance`` over ``polygons``;
    - ``goal_progress``: ``goal_progress`` (NaN without ``start_positions`` and ``goal_dir``);
    - ``arrival_fraction``: ``arrival_fraction`` (NaN without ``goal_dir`` and ``goal_offset``);
    - ``deviation_energy``: ``deviation_energy`` with ``interaction_range`` (Olfati-Saber's,
      over d_u²);
    - ``relative_connectivity``: ``relative_connectivity`` with ``interaction_range``;
    - ``cohesion_radius``: ``cohesion_radius``.

    Defaults: ``sensing_radius = 3.5·d_u``, ``link_distance = (1+√3)/2·d_u`` and
    ``safety_distance = 0.5·d_u``, as in ``FlockingParams``; ``interaction_range =
    INTERACTION_RANGE_DU·d_u`` = 1.2·d_u, Olfati-Saber's r = 1.2·d. The pair metrics share one
    neighbour query (of the largest radius) and the swarm metrics one labelling; each value
    is the one its own function returns, bit for bit. Metrics of motion or time (split/merge
    events, arrival time, ``order_parameter``, ``velocity_mismatch``) need more than one
    state and are left to the caller.
    """
    pos = _as_positions(positions)
    radii = _SummaryRadii.resolve(
        d_u, sensing_radius, tolerance, link_distance, safety_distance, interaction_range
    )
    # Every pair metric below selects its pairs from these by the test of its own radius.
    pairs = _pairs_within(pos, _positive(radii.widest, "radius"))
    out = _neighbour_summary(pos, pairs, radii)
    progress, arrived = _goal_summary(pos, start_positions, goal_dir, goal_offset)
    out |= _lattice_summary(pos, pairs, radii)
    out["min_obstacle_clearance"] = obstacle_clearance(pos, polygons)
    out["goal_progress"] = progress
    out["arrival_fraction"] = arrived
    out |= _flock_summary(pos, pairs, radii)
    return out


class _SummaryRadii(NamedTuple):
    """The distances ``summary`` measures with, defaults filled in and validated."""

    d_u: float
    sensing_radius: float
    link: float
    safety: float
    tolerance: float
    hexatic: float
    interaction: float

    @classmethod
    def resolve(
        cls,
        d_u: float,
        sensing_radius: float | None,
        tolerance: float,
        link_distance: float | None,
        safety_distance: float | None,
        interaction_range: float | None,
    ) -> _SummaryRadii:
        """``summary``'s arguments, with its defaults (checked in this order)."""
        du = _positive(d_u, "d_u")
        sb = 3.5 * du if sensing_radius is None else sensing_radius
        link = _positive(
            _default_link_distance(du) if link_distance is None else link_distance,
            "link_distance",
        )
        safety = _positive(
            0.5 * du if safety_distance is None else safety_distance, "safety_distance"
        )
        tol = _tolerance(tolerance)
        hexatic_r = _hexatic_radius(du, 1.2)
        interaction = _interaction_range(du, interaction_range)
        return cls(du, sb, link, safety, tol, hexatic_r, interaction)

    @property
    def widest(self) -> float:
        """The largest radius a pair metric of ``summary`` tests."""
        return max(
            (1 + self.tolerance) * self.d_u, self.link, self.safety, self.hexatic, self.interaction
        )


def _neighbour_summary(pos: FloatArray, pairs: Pairs, radii: _SummaryRadii) -> dict[str, Any]:
    """``summary``'s neighbours at d_u and ψ6 measures (``n_robots`` to ``psi6_global``)."""
    n = len(pos)
    counts = _counts_at_du(n, pairs, radii.d_u, radii.tolerance)
    hexatic = _nanmean(_hexatic_from_pairs(pos, pairs, radii.hexatic))
    psi6_nearest = _psi6_six_nearest(pos)
    return {
        "n_robots": n,
        "neighbors_at_du": counts.tolist(),
        "neighbor_histogram": neighbor_histogram(counts).tolist(),
        "mean_neighbors_at_du": float(counts.mean()) if n else math.nan,
        "six_neighbors": int(np.count_nonzero(counts == 6)),
        "hexatic_order": hexatic,
        "psi6_local": hexatic,
        "psi6_six_nearest": psi6_mean_modulus(psi6_nearest),
        "psi6_global": psi6_global_modulus(psi6_nearest),
    }


def _goal_summary(
    pos: FloatArray,
    start_positions: ArrayLike | None,
    goal_dir: ArrayLike | None,
    goal_offset: float | None,
) -> tuple[float, float]:
    """``summary``'s goal progress and arrival fraction, each NaN without its inputs."""
    progress = math.nan
    if start_positions is not None and goal_dir is not None:
        progress = goal_progress(pos, start_positions, goal_dir)
    arrived = math.nan
    if goal_dir is not None and goal_offset is not None:
        arrived = arrival_fraction(pos, goal_dir, goal_offset)
    return progress, arrived


def _lattice_summary(pos: FloatArray, pairs: Pairs, radii: _SummaryRadii) -> dict[str, Any]:
    """``summary``'s lattice and swarm measures (``distance_matrix_error`` to
    ``close_pairs``)."""
    links = _subset(pairs, radii.link)
    n_swarms, labels = _labels(len(pos), links)
    return {
        "distance_matrix_error": distance_matrix_error(pos, radii.sensing_radius, radii.d_u),
        "link_length_error": _link_error(links, radii.d_u),
        "n_components": n_swarms,
        "largest_swarm_aspect_ratio": _largest_aspect_ratio(pos, n_swarms, labels),
        "min_pair_distance": min_pair_distance(pos),
        "close_pairs": _close_from_pairs(_subset(pairs, radii.safety), radii.safety),
    }


def _flock_summary(pos: FloatArray, pairs: Pairs, radii: _SummaryRadii) -> dict[str, Any]:
    """``summary``'s measures of a flock (Olfati-Saber 2006): ``deviation_energy``,
    ``relative_connectivity``, ``cohesion_radius``."""
    proximity = _subset(pairs, radii.interaction)
    return {
        "deviation_energy": _deviation_from_pairs(proximity, radii.d_u),
        "relative_connectivity": _connectivity(len(pos), proximity),
        "cohesion_radius": cohesion_radius(pos),
    }
