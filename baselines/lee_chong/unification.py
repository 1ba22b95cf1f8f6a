"""Team unification (paper §4.3, Fig. 6): recognising another swarm, and joining it."""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from baselines.lee_chong.algorithm1 import phi_interaction
from baselines.lee_chong.geometry import (
    ANGLE_TIE,
    TIE,
    BoolArray,
    ComplexArray,
    IntArray,
    NeighborFrame,
    as_neighbors,
    mod_2pi,
    pick_least,
)
from baselines.lee_chong.maintenance import Triangle


@functools.lru_cache(maxsize=8)
def _node_pairs(n_nodes: int) -> tuple[IntArray, IntArray]:
    """The node pairs (i, j), i <= j, of the link graph."""
    i, j = np.triu_indices(n_nodes)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def other_swarm_slots(
    neighbors: ComplexArray, visible: BoolArray, link_distance: float, min_size: int
) -> tuple[BoolArray, BoolArray]:
    """How a robot recognises "another swarm" from its observation alone (paper §4.3).

    The robot and the robots it sees (``neighbors`` (N, K) complex, ``visible`` (N, K)) are
    nodes; two are linked when at most ``link_distance`` apart (the lattice link,
    (1+√3)/2·d_u by default: midway between d_u and the next lattice distance √3·d_u).
    Visible robots not connected to r_i through visible robots belong to another swarm; one
    is recognised when there are at least ``min_size`` of them.

    Returns:
        (detected (N,), other (N, K)): whether another swarm is seen, and which slots hold it.
    """
    n, k = visible.shape
    # Nodes along the first axis, robots along the last: every elementwise operation below
    # then runs over contiguous robots (on (N, K+1, K+1) blocks numpy's per-row overhead
    # costs more than the arithmetic). Hidden slots are NaN, so they link to nothing.
    # Single precision is plenty for a link test at ~1 d_u and halves the pairwise work.
    nodes = np.empty((k + 1, n), np.complex64)
    nodes[0] = 0.0  # r_i itself
    nodes[1:] = np.where(visible, neighbors, np.nan).T
    # Links are symmetric (|a - b| = |b - a| exactly), so each pair is tested once. A visible
    # node is linked to itself (|0| <= link), so reach below only grows.
    i, j = _node_pairs(k + 1)
    linked = np.abs(nodes[i] - nodes[j]) <= link_distance  # (pairs, N)
    # Breadth-first growth from r_i (node 0), one link per round, until nothing changes, on
    # bit sets: links[a, c] holds one bit per robot (np.packbits over the robot axis) saying
    # whether nodes a and c are linked, so one bytewise AND/OR acts for 8 robots at once.
    packed = np.packbits(linked, axis=-1)
    links = np.zeros((k + 1, k + 1, packed.shape[-1]), np.uint8)
    links[i, j] = packed
    links[j, i] = packed
    reach = links[0]  # r_i and the nodes linked to it
    for _ in range(k):
        grown = np.bitwise_or.reduce(links & reach[:, None, :], axis=0)
        if grown.tobytes() == reach.tobytes():  # an exact test on a few hundred bytes
            break
        reach = grown
    connected = np.unpackbits(reach[1:], axis=-1, count=n).T.view(bool)  # (N, K)
    other = visible & ~connected
    return other.sum(axis=1) >= min_size, other


def detects_other_swarm(
    neighbors: ArrayLike,
    mask: ArrayLike,
    *,
    link_distance: float,
    min_size: int = 1,
) -> tuple[BoolArray, BoolArray]:
    """``other_swarm_slots`` on real neighbours as the observation holds them: ``neighbors``
    (N, K, 2) or (N, 2K) relative positions, ``mask`` (N, K) (visible where > 0.5)."""
    z, visible = as_neighbors(neighbors, mask)
    return other_swarm_slots(z, visible, link_distance, min_size)


class Unification(NamedTuple):
    """Unification's result, in the goal frame (complex points, slot indices)."""

    ok: BoolArray
    """(N,) whether the rule applies: D_u non-empty, its arc not closed all round, and a
    robot in A(U). Elsewhere the policy falls back to maintenance."""
    triangle: Triangle
    """The chosen T_i and its target (meaningful where ``ok``); s2 is p_rn or p_ln."""
    ref: IntArray
    """(N,) slot of p_ref, the member of D_u closest in angle to G."""
    rn: IntArray
    """(N,) slot of p_rn, the clockwise end of r_i's own lattice arc (p_ref if none)."""
    ln: IntArray
    """(N,) slot of p_ln, its counter-clockwise end."""
    du_members: BoolArray
    """(N, K) the members of D_u."""


def _lattice_arc(
    frame: NeighborFrame,
    du_members: BoolArray,
    ref: IntArray,
    row_start: IntArray,
    reach: float,
) -> tuple[BoolArray, IntArray, IntArray, BoolArray]:
    """The 60° walks from p_ref through D_u: (closed (N,), p_rn slot (N,), p_ln slot (N,),
    on the arc (N, K)). ``closed``: the chain goes all round, r_i has no free side.

    Without a loop: sort D_u by angle counter-clockwise from p_ref; the counter-clockwise
    walk stops at the first gap wider than ``reach`` (60° + tolerance) between consecutive
    members, the clockwise walk (from p_ref downward through the wrap) at the last.
    Stepping to the farthest member within reach, as the paper's walk does, never crosses
    such a gap and never stops before one, so the end points are the same.
    """
    n, k = du_members.shape
    two_pi = 2 * math.pi
    ref_angle = frame.angle.ravel()[row_start + ref]
    offset = mod_2pi(frame.angle - ref_angle[:, None])  # (N, K), ccw from p_ref
    member_offset = np.where(du_members, offset, 2 * two_pi)
    order = member_offset.argsort(axis=1)
    # Row-major flat indices (row·K + slot): 1-D gathers are cheaper than 2-D ones or
    # take_along_axis on these small arrays.
    sorted_offset = member_offset.ravel()[order + row_start[:, None]]
    count = du_members.sum(axis=1)
    # gap j: from member j to member j + 1, and from the last member on round to p_ref (2π).
    # Only the gaps of members (j < count) are read below, so row-wise writes suffice.
    gap = np.empty((n, k))
    np.subtract(sorted_offset[:, 1:], sorted_offset[:, :-1], out=gap[:, :-1])
    np.subtract(2 * two_pi, sorted_offset[:, -1], out=gap[:, -1])
    last = row_start + np.maximum(count - 1, 0)  # the last member (count = 0: never read)
    gap.ravel()[last] = two_pi - sorted_offset.ravel()[last]
    wide = (gap > reach) & (np.arange(k) < count[:, None])
    ln = row_start + wide.argmax(axis=1)  # the first wide gap: p_ln is the member before it
    closed = ~wide.ravel()[ln]
    ln_slot = order.ravel()[ln]
    ln_offset = sorted_offset.ravel()[ln]
    after_last = k - wide[:, ::-1].argmax(axis=1)  # just after the last wide gap
    wrap = after_last >= count  # the open side is just clockwise of p_ref: p_rn = p_ref
    rn = row_start + np.minimum(after_last, k - 1)
    rn_slot = np.where(wrap, ref, order.ravel()[rn])
    rn_offset = np.where(wrap, two_pi, sorted_offset.ravel()[rn])
    on_arc = (offset <= ln_offset[:, None] + 1e-9) | (offset >= rn_offset[:, None] - 1e-9)
    return closed, rn_slot, ln_slot, on_arc


def unification_rule(
    frame: NeighborFrame,
    half_angle: float,
    d_u: float,
    du_tolerance: float,
    step_tolerance: float,
    other: BoolArray | None,
) -> Unification:
    """Team unification (paper §4.3, Fig. 6) in the goal frame ``frame``.

    D_u = the visible robots at about d_u (|dist − d_u| <= ``du_tolerance``·d_u). p_ref is
    the member of D_u closest in angle to G. From p_ref we step clockwise to the member
    that lies within the next 60° (+``step_tolerance``, radians) — the farthest such one —
    and repeat; the last reached is p_rn; counter-clockwise likewise gives p_ln. The arc
    from p_rn through p_ref to p_ln is r_i's own lattice side; A(U) is the part of A(G)
    (half-angle ``half_angle``, radians) outside it, holding no element of D_u.
    s1 = the nearest robot in A(U); s2 = p_rn or p_ln, whichever makes the path
    p_s1 → p_s2 → p_i shorter (ties: p_rn); p_ti = ``phi_interaction``.

    ``other`` (N, K), if given, restricts s1 to those slots: the policy passes the robots
    of the other swarm (``other_swarm_slots``). The paper's A(U) means the other swarm's
    side, but by angle alone a robot of r_i's own swarm just off the arc (e.g. a second
    lattice shell robot behind p_rn, once the lattice is slightly bent) falls into it and
    unification then pulls r_i along its own swarm (docs/controller.md, §8).
    """
    n, k = frame.distance.shape
    row_start = k * np.arange(n)
    du_members = frame.valid & (np.abs(frame.distance - d_u) <= du_tolerance * d_u)
    abs_angle = np.abs(frame.angle)
    # p_ref: least |angle| to G; mirror-image ties go by tie_key (the clockwise one).
    ref, has_du = pick_least(abs_angle, du_members, frame.tie_key, ANGLE_TIE)
    closed, rn, ln, on_arc = _lattice_arc(
        frame, du_members, ref, row_start, math.pi / 3 + step_tolerance
    )
    area = frame.valid & (abs_angle <= half_angle + 1e-9) & ~on_arc & ~du_members
    if other is not None:
        area &= other
    s1, found1 = pick_least(frame.distance, area, frame.tie_key, TIE * d_u)
    ok = has_du & ~closed & found1
    positions = frame.positions.ravel()
    p_s1, p_rn, p_ln = (
        positions[row_start + s1],
        positions[row_start + rn],
        positions[row_start + ln],
    )
    path_rn = np.abs(p_s1 - p_rn) + np.abs(p_rn)
    path_ln = np.abs(p_s1 - p_ln) + np.abs(p_ln)
    use_rn = path_rn <= path_ln + TIE * d_u
    p_s2 = np.where(use_rn, p_rn, p_ln)
    s2 = np.where(use_rn, rn, ln)
    target = phi_interaction(p_s1, p_s2, 0.0, d_u, 1.0 + 0j)
    return Unification(ok, Triangle(p_s1, p_s2, s1, s2, target), ref, rn, ln, du_members)
