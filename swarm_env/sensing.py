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

# Above this many robots the O(N^2) dense search loses to a k-d tree.
DENSE_MAX = 160


@dataclass
class Neighbors:
    """The K nearest robots within SB of each robot (world frame), nearest first.

    Attributes:
        index: (N, K) int, index of the neighbour; N (out of range) in unused slots.
        distance: (N, K) float, its distance; inf in unused slots.
        valid: (N, K) bool, whether the slot holds a robot.
    """

    index: np.ndarray
    distance: np.ndarray
    valid: np.ndarray


def nearest_neighbors(positions: np.ndarray, k: int, radius: float) -> Neighbors:
    """The ``k`` nearest other robots within ``radius`` of each robot, nearest first.

    Ties are broken by robot index, so the result does not depend on the search method.
    """
    n = len(positions)
    if n <= DENSE_MAX:
        kk = min(k, n - 1)
        if kk <= 0:
            index = np.full((n, k), n, dtype=np.intp)
            return Neighbors(index, np.full((n, k), np.inf), np.zeros((n, k), dtype=bool))
        # Squared distances from x and y separately: cheaper than an (N, N, 2) array.
        x, y = positions[:, 0], positions[:, 1]
        d2 = np.subtract.outer(x, x)
        np.square(d2, out=d2)
        dy = np.subtract.outer(y, y)
        np.square(dy, out=dy)
        d2 += dy
        np.fill_diagonal(d2, np.inf)
        d2[d2 > radius * radius] = np.inf
        if kk < n - 1:
            # The kk smallest per row (unordered), then order them: O(N) per row, not N log N.
            part = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
        else:
            part = np.broadcast_to(np.arange(n), (n, n))
        cand = np.take_along_axis(d2, part, axis=1)
        # Order by distance, ties by index, so the result does not depend on the method.
        key = np.lexsort((part, cand), axis=1)
        order = np.take_along_axis(part, key, axis=1)
        dist = np.sqrt(np.take_along_axis(cand, key, axis=1))
        if kk == n - 1:
            # All other robots are candidates; self (inf on the diagonal) sorts last: drop it.
            order, dist = order[:, :kk], dist[:, :kk]
    else:
        kk = min(k, n - 1)
        dist, order = cKDTree(positions).query(positions, k=kk + 1, distance_upper_bound=radius)
        # Drop each robot itself: it is in the row (distance 0), usually first, but a robot
        # coincident with it may come first, so remove it by index.
        is_self = order == np.arange(n)[:, None]
        has_self = is_self.any(axis=1)
        is_self[~has_self, -1] = True  # rows where self fell off the end: drop the last
        keep = ~is_self
        dist = dist[keep].reshape(n, kk)
        order = order[keep].reshape(n, kk)
        # Sort ties by index as the dense path does (cKDTree's tie order is arbitrary).
        key = np.lexsort((order, dist), axis=1)
        dist = np.take_along_axis(dist, key, axis=1)
        order = np.take_along_axis(order, key, axis=1)
    valid = np.isfinite(dist)
    order = np.where(valid, order, n)
    if kk < k:
        pad = k - kk
        order = np.pad(order, ((0, 0), (0, pad)), constant_values=n)
        dist = np.pad(dist, ((0, 0), (0, pad)), constant_values=np.inf)
        valid = np.pad(valid, ((0, 0), (0, pad)), constant_values=False)
    return Neighbors(order, dist, valid)


def to_local(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """World vectors (N, ..., 2) into each robot's frame: rotate by -angle of robot n.

    ``cos``/``sin`` are (N,) of each robot's frame angle. Elementwise, not a batched matmul:
    much cheaper for 2-D.
    """
    shape = (-1,) + (1,) * (vectors.ndim - 2)
    c, s = cos.reshape(shape), sin.reshape(shape)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([c * x + s * y, c * y - s * x], axis=-1)


def to_world(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Robot-frame vectors (N, ..., 2) into the world frame: rotate by +angle of robot n."""
    return to_local(vectors, cos, -sin)


def observe(
    positions: np.ndarray,
    frame_angles: np.ndarray,
    goal_dir: np.ndarray,
    obstacles: ObstacleField,
    params: FlockingParams,
    neighbors: Neighbors | None = None,
) -> tuple[np.ndarray, Neighbors]:
    """Every robot's observation, (N, obs_dim) float32, laid out as ``params.layout``.

    ``frame_angles[i]`` is the direction of robot i's x axis in the world frame.
    ``neighbors`` may be passed when already known for these positions.
    """
    n = len(positions)
    layout = params.layout
    k, n_rays, sb = params.n_neighbors, params.n_lidar_rays, params.sensing_radius
    if neighbors is None:
        neighbors = nearest_neighbors(positions, k, sb)
    cos, sin = np.cos(frame_angles), np.sin(frame_angles)
    obs = np.empty((n, layout.size), dtype=np.float32)

    obs[:, layout.goal] = to_local(np.broadcast_to(goal_dir, (n, 2)), cos, sin)

    padded = np.concatenate([positions, np.zeros((1, 2))])  # index N -> a dummy row
    rel = to_local(padded[neighbors.index] - positions[:, None, :], cos, sin)  # (N, K, 2)
    rel[~neighbors.valid] = 0.0
    obs[:, layout.neighbors] = rel.reshape(n, 2 * k)
    obs[:, layout.neighbor_mask] = neighbors.valid

    ray_angles = frame_angles[:, None] + (2 * np.pi / n_rays) * np.arange(n_rays)
    directions = np.stack([np.cos(ray_angles), np.sin(ray_angles)], axis=-1)
    obs[:, layout.lidar] = obstacles.lidar(positions, directions, sb)
    return obs, neighbors
