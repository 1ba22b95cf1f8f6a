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

The reward is the sum of the terms. A term is one ``RewardTerm`` of ``REWARD_TERMS`` (its
name and function) and its weight, a field of ``params.RewardWeights`` (params sits below
this module, so a config's weights are checked without the reward code; importing this
module checks that the two agree). docs/extending.md shows the recipe.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_env.metrics import swarm_labels
from swarm_env.params import FlockingParams, RewardWeights
from swarm_env.sensing import Neighbors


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


@dataclass(frozen=True)
class StepState:
    """What a reward term reads of one step, for every robot of one world.

    Attributes:
        positions: (N, 2) positions after the step.
        displacement: (N, 2) the moves actually made (after obstacle cuts).
        contacts: (N,) bool, a move cut by, or a push from, an obstacle.
        neighbors: the robots' observed neighbours after the step (``sensing.observe``).
        goal_dir: the (2,) direction of a light source at infinity, or each robot's (N, 2).
        params: the env's parameters (``params.reward_weights`` holds the weights).
        alive: (N,) bool, the robots that have not failed (None: all).
    """

    positions: np.ndarray
    displacement: np.ndarray
    contacts: np.ndarray
    neighbors: Neighbors
    goal_dir: np.ndarray
    params: FlockingParams
    alive: np.ndarray | None


@dataclass(frozen=True)
class RewardTerm:
    """One reward term: its name (a weight of ``params.RewardWeights`` and a key of every
    agent's infos) and ``fn(state, weight) -> (N,)``, the weighted term per robot."""

    name: str
    fn: Callable[[StepState, float], np.ndarray]


def _distance_matrix(s: StepState, w: float) -> np.ndarray:
    d_u = s.params.d_u
    cap = d_u * d_u
    # fmin takes the cap where a pair is missing (NaN) as well as where it is larger.
    errors = np.fmin(triangle_pair_errors(s.neighbors, d_u), cap)
    return -w * errors.sum(axis=1) / cap


def _goal_progress(s: StepState, w: float) -> np.ndarray:
    g, dp = s.goal_dir, s.displacement
    # one direction for all, or each robot's own: the row-wise dot product
    along = dp @ g if g.ndim == 1 else dp[:, 0] * g[:, 0] + dp[:, 1] * g[:, 1]
    return w * along / s.params.max_step


def _obstacle_contact(s: StepState, w: float) -> np.ndarray:
    return -w * s.contacts.astype(float)


def _safety(s: StepState, w: float) -> np.ndarray:
    return -w * (s.neighbors.distance[:, 0] < s.params.safety_distance)


def _isolation(s: StepState, w: float) -> np.ndarray:
    return -w * (~s.neighbors.valid[:, 0])


def _swarm(s: StepState, w: float) -> np.ndarray:
    if not w:  # off: the components are not computed
        return np.zeros(len(s.positions))
    return -w * outside_largest_swarm(s.positions, s.params.link_distance, s.alive)


REWARD_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("distance_matrix", _distance_matrix),
    RewardTerm("goal_progress", _goal_progress),
    RewardTerm("obstacle_contact", _obstacle_contact),
    RewardTerm("safety", _safety),
    RewardTerm("isolation", _isolation),
    RewardTerm("swarm", _swarm),
)
"""Every reward term, in infos order (the table of the module doc)."""

TERMS: tuple[str, ...] = tuple(t.name for t in REWARD_TERMS)
"""The terms' names: each agent's infos carry one value per name (``swarm_env.env``)."""

_WEIGHTS = tuple(f.name for f in dataclasses.fields(RewardWeights))
if _WEIGHTS != TERMS:  # a term needs its weight in params.RewardWeights, in the same order
    raise ImportError(f"rewards.REWARD_TERMS {TERMS} and params.RewardWeights {_WEIGHTS} differ")


def reward_terms(
    positions: np.ndarray,
    displacement: np.ndarray,
    contacts: np.ndarray,
    neighbors: Neighbors,
    goal_dir: np.ndarray,
    params: FlockingParams,
    alive: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Every weighted reward term of ``REWARD_TERMS``, each an (N,) float array, for the
    state after a step (``StepState`` says what each argument is)."""
    state = StepState(positions, displacement, contacts, neighbors, goal_dir, params, alive)
    w = params.reward_weights
    return {t.name: t.fn(state, getattr(w, t.name)) for t in REWARD_TERMS}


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
