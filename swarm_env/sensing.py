"""What each robot perceives: its K nearest robots within SB, the goal direction, and lidar.

Everything is vectorised over robots. Neighbour search is dense numpy for small swarms and
``scipy.spatial.cKDTree`` above ``DENSE_MAX`` robots (measured crossover, docs/performance.md);
both return the same neighbours, nearest first.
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


def nearest_neighbors(positions: np.ndarray, k: int, radius: float) -> Neighbors:
    """The ``k`` nearest other robots within ``radius`` of each robot, nearest first.

    Ties in distance are broken by robot index, so the result does not depend on the
    search method (dense below ``DENSE_MAX`` robots, a k-d tree above).
    """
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
) -> tuple[np.ndarray, Neighbors]:
    """Every robot's observation, (N, obs_dim) float32, laid out as ``params.layout``.

    ``frame_angles[i]`` is the direction of robot i's x axis in the world frame.
    ``ray_directions`` (``lidar_directions``) may be passed when the frames have not changed.
    """
    n = len(positions)
    layout = params.layout
    k, n_rays, sb = params.n_neighbors, params.n_lidar_rays, params.sensing_radius
    neighbors = nearest_neighbors(positions, k, sb)
    cos, sin = np.cos(frame_angles), np.sin(frame_angles)
    obs = np.empty((n, layout.size), dtype=np.float32)

    obs[:, 0], obs[:, 1] = to_frame(float(goal_dir[0]), float(goal_dir[1]), cos, sin)

    # Offsets to the neighbours, world frame; index N (unused slot) reads a dummy row.
    padded = np.concatenate([positions, np.zeros((1, 2))])
    offsets = padded[neighbors.index] - positions[:, None, :]  # (N, K, 2)
    offsets *= neighbors.valid[..., None]  # zero in unused slots
    neighbors.offsets = offsets
    start = layout.neighbors.start
    obs[:, start : start + 2 * k : 2], obs[:, start + 1 : start + 2 * k : 2] = to_frame(
        offsets[..., 0], offsets[..., 1], cos[:, None], sin[:, None]
    )
    obs[:, layout.neighbor_mask] = neighbors.valid

    if ray_directions is None:
        ray_directions = lidar_directions(frame_angles, n_rays)
    obs[:, layout.lidar] = obstacles.lidar(positions, ray_directions, sb)
    return obs, neighbors


def lidar_directions(frame_angles: np.ndarray, n_rays: int) -> np.ndarray:
    """World-frame unit directions of each robot's lidar rays: ray k at angle 2πk/L from the
    robot's x axis. (L, 2) when every robot shares one frame angle, else (N, L, 2)."""
    ray = (2 * np.pi / n_rays) * np.arange(n_rays)
    if len(frame_angles) and np.all(frame_angles == frame_angles[0]):
        angles = frame_angles[0] + ray
    else:
        angles = frame_angles[:, None] + ray
    return np.stack([np.cos(angles), np.sin(angles)], axis=-1)
