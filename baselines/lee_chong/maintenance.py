"""Team maintenance (paper §4.1): the neighbour choice of the sector rule.

Partition (§4.2) runs the same rule with A(|f|max) in place of A(G), so one kernel,
``sector_rule``, serves both; the policy gives each robot its own area direction and
half-angle.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from baselines.lee_chong.algorithm1 import phi_interaction
from baselines.lee_chong.geometry import (
    TIE,
    ComplexArray,
    FloatArray,
    IntArray,
    NeighborFrame,
    pick_least,
)

VIRTUAL = -1
"""Slot index standing for the virtual point p_v in ``Triangle.s1``/``s2``."""
NO_ROBOT = -2
"""Slot index meaning "no point at all" (a robot that sees nobody has no s2)."""


class Triangle(NamedTuple):
    """The triangle T_i = {p_i, p_s1, p_s2} each robot chose, and its target p_ti, as
    complex points in the frame of the area direction (multiply by the direction for the
    robot's frame)."""

    p_s1: ComplexArray
    """(N,) the first neighbour (p_v where virtual)."""
    p_s2: ComplexArray
    """(N,) the second neighbour (p_v where virtual)."""
    s1: IntArray
    """(N,) slot of s1; ``VIRTUAL`` for p_v."""
    s2: IntArray
    """(N,) slot of s2; ``VIRTUAL`` for p_v, ``NO_ROBOT`` when the robot sees nobody."""
    target: ComplexArray
    """(N,) p_ti from ``phi_interaction`` (p_v itself for a robot that sees nobody)."""


def sector_rule(
    frame: NeighborFrame, half_angle: float | FloatArray, d_u: float, d_v: float
) -> Triangle:
    """The neighbour choice of maintenance (§4.1) and partition (§4.2), in ``frame``.

    s1 = the nearest robot in the area (the sector of ``half_angle`` radians, a scalar or
    one value per robot (N,), around the frame's x axis, within SB), else the virtual point
    p_v at ``d_v`` along the x axis; s2 = the robot minimising |p_s1 − p_s2| + |p_s2 − p_i|
    (s1 excluded). A robot seeing one robot only, which is s1, completes its triangle with
    p_v (the paper's own stand-in for a missing neighbour). A robot seeing no robot gets
    p_v as its target. A robot coincident with p_i has no direction and is never chosen
    (``frame.valid``). Near-ties (within ``TIE``·d_u) go by ``frame.tie_key``, never by a
    slot's position in the array.
    """
    n, k = frame.distance.shape
    rows = np.arange(n)
    tie = TIE * d_u
    limit = np.asarray(half_angle, dtype=np.float64) + 1e-9
    area = frame.valid & (np.abs(frame.angle) <= (limit[:, None] if limit.ndim else limit))
    s1_slot, found1 = pick_least(frame.distance, area, frame.tie_key, tie)
    p_s1 = np.where(found1, frame.positions[rows, s1_slot], d_v)  # else p_v, at d_v along x
    path = np.abs(frame.positions - p_s1[:, None]) + frame.distance
    not_s1 = np.arange(k) != np.where(found1, s1_slot, k)[:, None]
    s2_slot, found2 = pick_least(path, frame.valid & not_s1, frame.tie_key, tie)
    # A lone s1 completes its triangle with p_v.
    p_s2 = np.where(found2, frame.positions[rows, s2_slot], d_v)
    target = phi_interaction(p_s1, p_s2, 0.0, d_u, 1.0 + 0j)
    nobody = ~(found1 | found2)
    target = np.where(nobody, d_v, target)
    s1 = np.where(found1, s1_slot, VIRTUAL)
    s2 = np.where(found2, s2_slot, np.where(found1, VIRTUAL, NO_ROBOT))
    return Triangle(p_s1, p_s2, s1.astype(np.intp), s2.astype(np.intp), target)
