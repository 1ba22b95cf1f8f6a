"""Per-robot reward terms. Each term is returned separately so ``infos`` can report it.

The reward must not depend on which policy acts, so the triangle of the Distance Matrix
(paper eq. 1) is taken from the robot's own observation by a fixed rule, never from a
controller's choice: T_i = {p_i, s1, s2} with s1 its nearest observed robot and s2 the
observed robot on the shortest path p_i -> s2 -> s1 (the paper's rule for s2, §4.1). The
same rule defines the ``distance_matrix_error`` metric, so a perfect lattice scores 0.

| term              | value per robot and step                                               |
|-------------------|------------------------------------------------------------------------|
| distance_matrix   | -w · Σ over the 3 pairs (m,n) of T_i of min((dist - d_u)², d_u²) / d_u² |
|                   |   (a missing neighbour counts as the cap d_u² for its pairs), in [-3w, 0] |
| goal_progress     | +w · (Δp · G_i) / max_step, in [-w, w] (the displacement actually made) |
| obstacle_contact  | -w if the robot's move was cut by, or it was pushed by, an obstacle     |
| safety            | -w if its nearest robot is closer than ``safety_distance``              |
| isolation         | -w if it sees no robot within SB                                       |
| swarm             | -w if it is not in the largest swarm of its world (default w = 0: off) |

G_i is the goal direction robot i sensed (in the observation it acted on, before its move):
the scenario's one direction G when the light source is at infinity, or its own
unit(goal_point − p_i) when the source is a point (``sensing.goal_directions``), so the
term pays the move toward the light source as the robot saw it.

``swarm`` reads the world, not the robot's observation: a swarm is a connected component
of the link graph (robots within ``link_distance`` = (1+√3)/2 d_u, ``metrics.
swarm_labels``, the metric's definition), and every robot outside the largest one (ties:
the swarm of the lowest robot index) is docked. It pays a group that falls behind or runs
ahead to rejoin, which ``isolation`` (a robot alone) does not. Failed robots are not in the
graph and get 0. With weight 0 the components are not computed.

The reward is the sum of the terms.
"""

from __future__ import annotations

import numpy as np

from swarm_env.metrics import swarm_labels
from swarm_env.params import FlockingParams
from swarm_env.sensing import Neighbors

TERMS = ("distance_matrix", "goal_progress", "obstacle_contact", "safety", "isolation", "swarm")


def triangle_pair_errors(neighbors: Neighbors, d_u: float) -> np.ndarray:
    """(N, 3) squared errors (dist - d_u)² of the pairs (i,s1), (i,s2), (s1,s2) of T_i.

    As ``swarm_env.metrics.triangle_errors``: s1 is the nearest observed robot, s2 the
    observed robot (≠ s1) minimising dist(p_s1, p_s2) + dist(p_s2, p_i), the paper's rule
    for s2 (§4.1). Here s2 is sought among the K observed robots (what the robot sees).
    NaN where a neighbour is missing. Needs ``neighbors.offsets`` (set by ``observe``).
    """
    assert neighbors.offsets is not None, "call sensing.observe first"
    n, k = neighbors.index.shape
    out = np.full((n, 3), np.nan)
    valid, distance = neighbors.valid, neighbors.distance
    out[:, 0] = np.where(valid[:, 0], distance[:, 0], np.nan)
    if k >= 2:
        rel = neighbors.offsets - neighbors.offsets[:, :1]  # p_k - p_s1
        legs = np.hypot(rel[..., 0], rel[..., 1])  # dist(p_s1, p_k)
        cost = np.where(valid, distance + legs, np.inf)
        cost[:, 0] = np.inf
        rows = np.arange(n)
        s2 = np.argmin(cost, axis=1)
        has_two = valid[:, 1]
        out[has_two, 1] = distance[rows, s2][has_two]
        out[has_two, 2] = legs[rows, s2][has_two]
    out -= d_u
    return np.square(out, out=out)


def reward_terms(
    positions: np.ndarray,
    displacement: np.ndarray,
    contacts: np.ndarray,
    neighbors: Neighbors,
    goal_dir: np.ndarray,
    params: FlockingParams,
    alive: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Every weighted reward term, each an (N,) float array, for the state after a step.
    ``goal_dir`` is the one (2,) direction of a light source at infinity or each robot's
    own (N, 2) (see the module doc). ``alive`` (N,) bool marks the robots that have not
    failed (None: all)."""
    w = params.reward_weights
    d_u = params.d_u
    cap = d_u * d_u
    # fmin takes the cap where a pair is missing (NaN) as well as where it is larger.
    errors = np.fmin(triangle_pair_errors(neighbors, d_u), cap)
    nearest = neighbors.distance[:, 0]
    if goal_dir.ndim == 1:
        along = displacement @ goal_dir
    else:  # each robot's own direction: the row-wise dot product
        along = displacement[:, 0] * goal_dir[:, 0] + displacement[:, 1] * goal_dir[:, 1]
    return {
        "distance_matrix": -w.distance_matrix * errors.sum(axis=1) / cap,
        "goal_progress": w.goal_progress * along / params.max_step,
        "obstacle_contact": -w.obstacle_contact * contacts.astype(float),
        "safety": -w.safety * (nearest < params.safety_distance),
        "isolation": -w.isolation * (~neighbors.valid[:, 0]),
        "swarm": (
            -w.swarm * outside_largest_swarm(positions, params.link_distance, alive)
            if w.swarm
            else np.zeros(len(positions))
        ),
    }


def outside_largest_swarm(
    positions: np.ndarray, link_distance: float, alive: np.ndarray | None = None
) -> np.ndarray:
    """(N,) float: 1 for a live robot outside its world's largest swarm, else 0 (see the
    module doc). One connected-components pass over the live robots."""
    n = len(positions)
    out = np.zeros(n)
    live = np.arange(n) if alive is None else np.flatnonzero(alive)
    if live.size == 0:
        return out
    _, labels = swarm_labels(positions[live], link_distance)
    sizes = np.bincount(labels)
    out[live] = labels != int(np.argmax(sizes))  # argmax: the first largest on a tie
    return out


def total_reward(terms: dict[str, np.ndarray]) -> np.ndarray:
    """The reward: the sum of the terms."""
    total = terms[TERMS[0]].astype(np.float64)  # a copy, whatever the terms' dtype
    for name in TERMS[1:]:
        total += terms[name]
    return total
