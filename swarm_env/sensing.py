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

# Above this many robots the O(N^2) dense search loses to a k-d tree (measured with K = 16:
# equal near 50 robots, the tree 1.4x faster at 100; docs/performance.md).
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
    if kk <= 0:
        index = np.full((n, k), n, dtype=np.intp)
        return Neighbors(index, np.full((n, k), np.inf), np.zeros((n, k), dtype=bool))
    rows = np.arange(n)[:, None]
    if n <= DENSE_MAX:
        # Squared distances from x and y separately: cheaper than an (N, N, 2) array.
        x, y = positions[:, 0], positions[:, 1]
        d2 = np.subtract.outer(x, x)
        np.square(d2, out=d2)
        dy = np.subtract.outer(y, y)
        np.square(dy, out=dy)
        d2 += dy
        d2[d2 > radius * radius] = np.inf
        np.fill_diagonal(d2, np.inf)
        if kk < n - 1:
            # The kk smallest per row (unordered): O(N) per row, not N log N.
            index = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
        else:
            # Every other robot is a candidate; self (inf on the diagonal) sorts last.
            index = np.broadcast_to(np.arange(n), (n, n))
        d2 = d2[rows, index]
        key = np.argsort(d2, axis=1, kind="stable")
        index, dist = index[rows, key][:, :kk], np.sqrt(d2[rows, key][:, :kk])
        index = np.where(np.isfinite(dist), index, n)
    else:
        # cKDTree marks missing neighbours with index n and distance inf, as we do.
        dist, index = cKDTree(positions).query(positions, k=kk + 1, distance_upper_bound=radius)
        if (index[:, 0] == rows[:, 0]).all():
            dist, index = dist[:, 1:], index[:, 1:]
        else:
            # A robot coincident with another may not come first in its own row: drop each
            # robot by index (or the last column where it fell off the end).
            drop = index == rows
            drop[~drop.any(axis=1), -1] = True
            dist, index = dist[~drop].reshape(n, kk), index[~drop].reshape(n, kk)
    if np.any(dist[:, 1:] == dist[:, :-1]):
        # Exact ties (rare with real positions): order them by index, as documented.
        key = np.lexsort((index, dist), axis=1)
        dist, index = dist[rows, key], index[rows, key]
    if kk < k:
        pad = ((0, 0), (0, k - kk))
        index = np.pad(index, pad, constant_values=n)
        dist = np.pad(dist, pad, constant_values=np.inf)
    return Neighbors(index, dist, np.isfinite(dist))


def to_local(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """World vectors (N, ..., 2) into each robot's frame: rotate by -angle of robot n.

    ``cos``/``sin`` are (N,) of each robot's frame angle. Elementwise, not a batched matmul:
    much cheaper for 2-D.
    """
    shape = (-1,) + (1,) * (vectors.ndim - 2)
    c, s = cos.reshape(shape), sin.reshape(shape)
    x, y = vectors[..., 0], vectors[..., 1]
    out = np.empty(np.broadcast_shapes(vectors.shape, (*c.shape, 1)))
    out[..., 0] = c * x + s * y
    out[..., 1] = c * y - s * x
    return out


def to_world(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Robot-frame vectors (N, ..., 2) into the world frame: rotate by +angle of robot n."""
    return to_local(vectors, cos, -sin)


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

    obs[:, layout.goal] = to_local(np.broadcast_to(goal_dir, (n, 2)), cos, sin)

    padded = np.concatenate([positions, np.zeros((1, 2))])  # index N -> a dummy row
    offsets = padded[neighbors.index] - positions[:, None, :]  # (N, K, 2) world frame
    offsets[~neighbors.valid] = 0.0
    neighbors.offsets = offsets
    obs[:, layout.neighbors] = to_local(offsets, cos, sin).reshape(n, 2 * k)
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
