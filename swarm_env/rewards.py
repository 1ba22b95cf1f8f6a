"""Per-robot reward terms. Each term is returned separately so ``infos`` can report it.

The reward must not depend on which policy acts, so the triangle of the Distance Matrix
(paper eq. 1) is taken from the robot's own observation: T_i = {p_i, its two nearest robots
within SB}, never from a controller's choice of s1/s2.

| term              | value per robot and step                                               |
|-------------------|------------------------------------------------------------------------|
| distance_matrix   | -w · Σ over the 3 pairs (m,n) of T_i of min((dist - d_u)², d_u²) / d_u² |
|                   |   (a missing neighbour counts as the cap d_u² for its pairs), in [-3w, 0] |
| goal_progress     | +w · (Δp · G) / max_step, in [-w, w] (the displacement actually made)   |
| obstacle_contact  | -w if the robot's move was cut by, or it was pushed by, an obstacle     |
| safety            | -w if its nearest robot is closer than ``safety_distance``              |
| isolation         | -w if it sees no robot within SB                                       |

The reward is the sum of the terms.
"""

from __future__ import annotations

import numpy as np

from swarm_env.params import FlockingParams
from swarm_env.sensing import Neighbors

TERMS = ("distance_matrix", "goal_progress", "obstacle_contact", "safety", "isolation")


def triangle_pair_errors(positions: np.ndarray, neighbors: Neighbors, d_u: float) -> np.ndarray:
    """(N, 3) squared errors (dist - d_u)² of the pairs (i,s1), (i,s2), (s1,s2) of T_i.

    s1, s2 are the two nearest robots within SB; NaN where a neighbour is missing.
    """
    n = len(positions)
    padded = np.concatenate([positions, np.full((1, 2), np.nan)])
    p1 = padded[neighbors.index[:, 0]]
    p2 = padded[neighbors.index[:, 1]]
    d_1 = np.where(neighbors.valid[:, 0], neighbors.distance[:, 0], np.nan)
    d_2 = np.where(neighbors.valid[:, 1], neighbors.distance[:, 1], np.nan)
    d_12 = np.hypot(*(p1 - p2).T) if n else np.empty(0)
    return (np.stack([d_1, d_2, d_12], axis=1) - d_u) ** 2


def reward_terms(
    positions: np.ndarray,
    displacement: np.ndarray,
    contacts: np.ndarray,
    neighbors: Neighbors,
    goal_dir: np.ndarray,
    params: FlockingParams,
) -> dict[str, np.ndarray]:
    """Every weighted reward term, each an (N,) float array, for the state after a step."""
    w = params.reward_weights
    d_u = params.d_u
    cap = d_u * d_u
    errors = np.minimum(
        np.nan_to_num(triangle_pair_errors(positions, neighbors, d_u), nan=cap), cap
    )
    nearest = neighbors.distance[:, 0]
    return {
        "distance_matrix": -w.distance_matrix * errors.sum(axis=1) / cap,
        "goal_progress": w.goal_progress * (displacement @ goal_dir) / params.max_step,
        "obstacle_contact": -w.obstacle_contact * contacts.astype(float),
        "safety": -w.safety * (nearest < params.safety_distance),
        "isolation": -w.isolation * (~neighbors.valid[:, 0]),
    }


def total_reward(terms: dict[str, np.ndarray]) -> np.ndarray:
    """The reward: the sum of the terms."""
    return np.sum([terms[name] for name in TERMS], axis=0)
