"""What each robot perceives: its K nearest robots within SB, its goal direction, and lidar.

The goal direction is the light source's (paper §5): one direction G for every robot when
the source is at infinity, or each robot's own G_i = unit(goal_point − p_i) when the
scenario's light source is a point (``goal_directions``; docs/goal.md).

Everything is vectorised over robots. Neighbour search is dense numpy for small swarms and
``scipy.spatial.cKDTree`` above ``DENSE_MAX`` robots (measured crossover, docs/performance.md);
both return the same neighbours, nearest first.

The robustness options (``FlockingParams.obs_noise``, ``sensing_radius_spread`` and the
failed robots of ``failure_rate``) enter here as three optional inputs of ``observe``: a
per-robot sensing radius, a mask of the robots that can be sensed, and the generator that
draws the observation noise. Left out, ``observe`` computes exactly what it did without them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from swarm_env.obstacles import ObstacleField
from swarm_env.params import FlockingParams

# Above this many robots the O(N^2) dense search loses to a k-d tree; the crossover is
# measured by scripts/neighbor_crossover.py (figures in docs/performance.md).
DENSE_MAX = 48


@dataclass
class Neighbors:
    """The K nearest robots within SB of each robot (world frame), nearest first.

    Attributes:
        index: (N, K) int, index of the neighbour; N (out of range) in unused slots.
        distance: (N, K) float, its distance; inf in unused slots.
        valid: (N, K) bool, whether the slot holds a robot.
        offsets: (N, K, 2) world-frame vectors from the robot to each neighbour (0 in unused
            slots); filled by ``observe``.
    """

    index: np.ndarray
    distance: np.ndarray
    valid: np.ndarray
    offsets: np.ndarray | None = None


def nearest_neighbors(
    positions: np.ndarray,
    k: int,
    radius: float | np.ndarray,
    visible: np.ndarray | None = None,
) -> Neighbors:
    """The ``k`` nearest other robots within ``radius`` of each robot, nearest first.

    ``radius`` is one number or each robot's own (N,) radius (robot i sees j when
    dist(i, j) <= radius[i]); ``visible`` (N,) bool, if given, limits the robots that can be
    seen (the others still look). Ties in distance are broken by robot index, so the
    result does not depend on the search method (dense below ``DENSE_MAX`` robots, a k-d
    tree above).
    """
    if visible is not None or np.ndim(radius) != 0:
        radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(positions),))
        return _nearest_masked(positions, k, radii, visible)
    radius = float(radius)
    n = len(positions)
    kk = min(k, n - 1)
    # Unused slots (fewer than k other robots, or fewer within radius): index n, distance inf.
    index = np.full((n, k), n, dtype=np.intp)
    dist = np.full((n, k), np.inf)
    if kk <= 0:
        return Neighbors(index, dist, np.zeros((n, k), dtype=bool))
    if n <= DENSE_MAX:
        # Distances from x and y separately: cheaper than an (N, N, 2) array.
        x, y = positions[:, 0], positions[:, 1]
        d = np.subtract.outer(x, x)
        np.square(d, out=d)
        dy = np.subtract.outer(y, y)
        np.square(dy, out=dy)
        d += dy
        np.sqrt(d, out=d)
        d[d > radius] = np.inf
        d.flat[:: n + 1] = np.inf  # self sorts last
        # A stable sort of each whole row orders equal distances by robot index, as
        # documented; at N <= DENSE_MAX it is cheaper than a partition plus a sort.
        order = np.argsort(d, axis=1, kind="stable")[:, :kk]
        near = d[np.arange(n)[:, None], order]
        found = np.isfinite(near)
        dist[:, :kk] = near
        index[:, :kk] = np.where(found, order, n)
        return Neighbors(index, dist, np.isfinite(dist))
    # cKDTree marks missing neighbours with index n and distance inf, as we do.
    rows = np.arange(n)[:, None]
    d_k, i_k = cKDTree(positions).query(positions, k=kk + 1, distance_upper_bound=radius)
    if (i_k[:, 0] == rows[:, 0]).all():
        d_k, i_k = d_k[:, 1:], i_k[:, 1:]
    else:
        # A robot coincident with another may not come first in its own row: drop each
        # robot by index (or the last column where it fell off the end).
        drop = i_k == rows
        drop[~drop.any(axis=1), -1] = True
        d_k, i_k = d_k[~drop].reshape(n, kk), i_k[~drop].reshape(n, kk)
    if np.any((d_k[:, 1:] == d_k[:, :-1]) & np.isfinite(d_k[:, 1:])):
        # Exact ties (rare with real positions): order them by index, as documented.
        key = np.lexsort((i_k, d_k), axis=1)
        d_k, i_k = d_k[rows, key], i_k[rows, key]
    dist[:, :kk], index[:, :kk] = d_k, i_k
    return Neighbors(index, dist, np.isfinite(dist))


def _nearest_masked(
    positions: np.ndarray, k: int, radii: np.ndarray, visible: np.ndarray | None
) -> Neighbors:
    """``nearest_neighbors`` with a radius per robot and only ``visible`` robots seen."""
    n = len(positions)
    index = np.full((n, k), n, dtype=np.intp)
    dist = np.full((n, k), np.inf)
    targets = np.arange(n) if visible is None else np.flatnonzero(visible)
    m = len(targets)
    kk = min(k, m)
    if kk == 0:
        return Neighbors(index, dist, np.zeros((n, k), dtype=bool))
    rows = np.arange(n)[:, None]
    if n <= DENSE_MAX:
        t = positions[targets]
        # The same arithmetic as the plain search, so equal inputs give equal distances.
        d = np.square(np.subtract.outer(positions[:, 0], t[:, 0]))
        d += np.square(np.subtract.outer(positions[:, 1], t[:, 1]))
        np.sqrt(d, out=d)  # (N, M)
        d[d > radii[:, None]] = np.inf
        d[targets, np.arange(m)] = np.inf  # no robot sees itself
        order = np.argsort(d, axis=1, kind="stable")[:, :kk]  # ties: by robot index
        near = d[rows, order]
        dist[:, :kk] = near
        index[:, :kk] = np.where(np.isfinite(near), targets[order], n)
        return Neighbors(index, dist, np.isfinite(dist))
    q = min(kk + 1, m)  # one more than needed: a robot may find itself
    d_q, i_q = cKDTree(positions[targets]).query(
        positions, k=q, distance_upper_bound=float(radii.max())
    )
    d_q, i_q = d_q.reshape(n, q), i_q.reshape(n, q)
    found = i_q < m
    g = np.where(found, targets[np.minimum(i_q, m - 1)], n)
    d_q = np.where(found & (g != rows) & (d_q <= radii[:, None]), d_q, np.inf)
    g = np.where(np.isfinite(d_q), g, n)
    key = np.lexsort((g, d_q), axis=1)[:, :kk]  # nearest first, ties by index, misses last
    dist[:, :kk], index[:, :kk] = d_q[rows, key], g[rows, key]
    return Neighbors(index, dist, np.isfinite(dist))


def goal_directions(
    positions: np.ndarray, goal_point: np.ndarray, goal_dir: np.ndarray, tiny: float
) -> np.ndarray:
    """Each robot's unit direction to the light source at ``goal_point`` (2,), as an (N, 2)
    float64 array in the world frame: G_i = (goal_point − p_i)/|goal_point − p_i|. A robot
    within ``tiny`` (the world uses 1e-9·d_u) of the point, where the direction is
    undefined, gets ``goal_dir`` (the scenario's axis). Vectorised over robots."""
    d = goal_point - positions  # a new (N, 2) array
    r = np.hypot(d[:, 0], d[:, 1])
    near = r <= tiny
    if near.any():
        d[near] = goal_dir
        r[near] = 1.0
    d /= r[:, None]
    return d


def to_frame(
    x: np.ndarray | float, y: np.ndarray | float, cos: np.ndarray, sin: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Components of world vectors (x, y) in frames turned by angle a (``cos``/``sin`` of a,
    broadcast against x and y): the vectors rotated by -a. ``to_frame(x, y, cos, -sin)``
    rotates by +a, from those frames back to the world. Two arrays, not an (..., 2) stack:
    callers write the components where they belong, with no temporary in between."""
    return cos * x + sin * y, cos * y - sin * x


def observe(
    positions: np.ndarray,
    frame_angles: np.ndarray,
    goal_dir: np.ndarray,
    obstacles: ObstacleField,
    params: FlockingParams,
    ray_directions: np.ndarray | None = None,
    *,
    radii: np.ndarray | None = None,
    visible: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, Neighbors]:
    """Every robot's observation, (N, obs_dim) float32, laid out as ``params.layout``.

    ``frame_angles[i]`` is the direction of robot i's x axis in the world frame.
    ``goal_dir`` (world frame, unit) is either one (2,) direction that every robot senses
    (a light source at infinity) or (N, 2), each robot's own (``goal_directions``); the
    observation's goal slot holds it in the robot's frame.
    ``ray_directions`` (``lidar_directions``) may be passed when the frames have not changed.
    ``radii`` (N,) are the robots' own sensing radii (default: SB for all), ``visible`` (N,)
    bool the robots that can be sensed (default: all). With ``rng`` and a nonzero
    ``params.obs_noise`` the neighbour offsets and lidar ranges get the noise that
    ``FlockingParams.obs_noise`` defines (drawn from ``rng``: (N, K) range, (N, K) bearing,
    then (N, L) lidar standard normals); the returned ``Neighbors`` stay the true ones.
    """
    n = len(positions)
    layout = params.layout
    k, n_rays = params.n_neighbors, params.n_lidar_rays
    sb: float | np.ndarray = params.sensing_radius if radii is None else radii
    neighbors = nearest_neighbors(positions, k, sb, visible)
    cos, sin = np.cos(frame_angles), np.sin(frame_angles)
    obs = np.empty((n, layout.size), dtype=np.float32)

    goal_dir = np.asarray(goal_dir)
    if goal_dir.shape == (2,):
        obs[:, 0], obs[:, 1] = to_frame(float(goal_dir[0]), float(goal_dir[1]), cos, sin)
    elif goal_dir.shape == (n, 2):
        obs[:, 0], obs[:, 1] = to_frame(goal_dir[:, 0], goal_dir[:, 1], cos, sin)
    else:
        raise ValueError(f"goal_dir must have shape (2,) or ({n}, 2), got {goal_dir.shape}")

    # Offsets to the neighbours, world frame; index N (unused slot) reads a dummy row.
    padded = np.concatenate([positions, np.zeros((1, 2))])
    offsets = padded[neighbors.index] - positions[:, None, :]  # (N, K, 2)
    offsets *= neighbors.valid[..., None]  # zero in unused slots
    neighbors.offsets = offsets
    start = layout.neighbors.start
    x, y = to_frame(offsets[..., 0], offsets[..., 1], cos[:, None], sin[:, None])
    noisy = rng is not None and params.obs_noise != (0.0, 0.0)
    sb_col = sb if radii is None else radii[:, None]
    if noisy:
        assert rng is not None
        x, y = _noisy_offsets(x, y, neighbors.distance, sb_col, params.obs_noise, rng)
    obs[:, start : start + 2 * k : 2], obs[:, start + 1 : start + 2 * k : 2] = x, y
    obs[:, layout.neighbor_mask] = neighbors.valid

    if ray_directions is None:
        ray_directions = lidar_directions(frame_angles, n_rays)
    # No echo reads SB for every robot (the layout's code for "nothing"), so "range < SB"
    # means a hit whatever a robot's own SB_i: a robot's lidar reaches min(SB_i, SB), and
    # an echo beyond a short-sighted robot's SB_i reads SB, as no echo.
    nominal = params.sensing_radius
    ranges = obstacles.lidar(positions, ray_directions, nominal)
    lidar_reach: float | np.ndarray = nominal
    if radii is not None:
        lidar_reach = np.minimum(radii, nominal)[:, None]
        ranges[ranges > lidar_reach] = nominal
    if noisy:
        assert rng is not None
        eps = rng.standard_normal(ranges.shape)
        hit = ranges < nominal  # a ray with no echo reads SB exactly
        scaled = np.clip(ranges * (1.0 + params.obs_noise[0] * eps), 0.0, lidar_reach)
        ranges = np.where(hit, scaled, ranges)
    obs[:, layout.lidar] = ranges
    return obs, neighbors


def _noisy_offsets(
    x: np.ndarray,
    y: np.ndarray,
    distance: np.ndarray,
    sb: float | np.ndarray,
    sigma: tuple[float, float],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour offsets (N, K) in the robot frame with range and bearing noise: range
    r -> clip(r·(1 + σ_r·ε₁), 0, SB_i), bearing θ -> θ + σ_b·ε₂. Empty slots stay 0."""
    eps_r = rng.standard_normal(x.shape)
    eps_b = rng.standard_normal(x.shape)
    # The range factor, capped so the noisy range stays within SB_i (inf distance: empty
    # slot, factor 0; distance 0: a coincident robot, whose offset is 0 whatever the factor).
    with np.errstate(divide="ignore"):
        cap = np.asarray(sb) / distance
    factor = np.clip(1.0 + sigma[0] * eps_r, 0.0, cap)
    turn = sigma[1] * eps_b
    c, s = np.cos(turn) * factor, np.sin(turn) * factor
    nx, ny = c * x - s * y, s * x + c * y
    # Rounding could lift a component a hair above SB_i; the observation bounds are SB_max.
    np.clip(nx, -np.asarray(sb), sb, out=nx)
    np.clip(ny, -np.asarray(sb), sb, out=ny)
    return nx, ny


def lidar_directions(frame_angles: np.ndarray, n_rays: int) -> np.ndarray:
    """World-frame unit directions of each robot's lidar rays: ray k at angle 2πk/L from the
    robot's x axis. (L, 2) when every robot shares one frame angle, else (N, L, 2)."""
    ray = (2 * np.pi / n_rays) * np.arange(n_rays)
    if len(frame_angles) and np.all(frame_angles == frame_angles[0]):
        angles = frame_angles[0] + ray
    else:
        angles = frame_angles[:, None] + ray
    return np.stack([np.cos(angles), np.sin(angles)], axis=-1)
