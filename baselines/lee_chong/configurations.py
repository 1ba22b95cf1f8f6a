"""Unification's objective (paper §4.3, eqs. 11–12): the site with the most configurations.

§4.3 says that r_i "attempts to reach the maximum number of desired configurations
max[Σ_k (E_i)_k]", up to six (a hexagon of equilateral triangles around r_i). Here that
objective is a choice of the pair (s1, s2) of ALGORITHM-1: each pair of visible robots about
d_u apart defines a *site*, the apex p of the equilateral triangle on them on r_i's side
(the fixed point of ALGORITHM-1 with that pair), and the site scores the configurations r_i
would have there: the number of visible robots at d_u from it, at most six. r_i takes the
pair of its best site and moves by ALGORITHM-1. The claim rule keeps two robots from
running for one site and a robot from leaving a good site for an equal one:

- a site is **free** when no visible robot is closer to it than (1 − tolerance)·d_u;
- r_i may **claim** a site only when it is nearer to it than every robot it sees;
- r_i **holds** its own site (one within d_u/2 of it) when that has at least as many
  configurations as it has now; it **moves** to another site only when that has at least
  ``gain`` more.

A robot inside a perfect lattice thus keeps its place in any orientation to G (its own
site has six configurations), a robot at the edge of a void moves to the free site with
the most robots at d_u, and a robot whose pairs are all off d_u falls back to the rules of
§4.1–4.3 (``ok`` False). Vectorised over robots (no loop over robots or pairs); near-ties
are broken by the fixed order on directions, so no choice depends on the slot order.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from baselines.lee_chong.algorithm1 import phi_interaction
from baselines.lee_chong.geometry import (
    SQRT3,
    TIE,
    BoolArray,
    ComplexArray,
    IntArray,
    NeighborFrame,
    pick_least,
    tie_key,
)

MAX_CONFIGURATIONS = 6
"""At most six equilateral triangles meet at a robot (§4.3: "s will not exceed 6")."""
OWN_SITE = 0.5
"""A site within this (times d_u) of r_i is r_i's own: distinct sites of a lattice are d_u
apart, so a robot is never within d_u/2 of two of them."""


@functools.lru_cache(maxsize=8)
def _slot_pairs(n_slots: int) -> tuple[IntArray, IntArray]:
    """The slot pairs (a, b), a < b, of ``n_slots`` slots."""
    a, b = np.triu_indices(n_slots, 1)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


class Sites(NamedTuple):
    """The best site of each robot, in the frame of ``configuration_sites``' input."""

    ok: BoolArray
    """(N,) whether r_i holds or moves to a site (else the other rules act)."""
    target: ComplexArray
    """(N,) p_ti = ALGORITHM-1 with the site's pair (meaningful where ``ok``)."""
    s1: IntArray
    """(N,) slot of the pair's first robot."""
    s2: IntArray
    """(N,) slot of its second robot."""
    configurations: IntArray
    """(N,) robots at d_u from the chosen site (at most six)."""
    current: IntArray
    """(N,) robots at d_u from r_i now (at most six)."""


def configuration_sites(
    frame: NeighborFrame,
    d_u: float,
    tolerance: float,
    reach: float,
    gain: int,
) -> Sites:
    """Each robot's best site (module docstring) in ``frame``.

    ``tolerance``: a robot is at d_u from a point when |dist − d_u| <= tolerance·d_u, and a
    pair is a lattice edge when its length is; ``reach``: the pair's robots lie within
    reach·d_u of r_i; ``gain``: how many more configurations a site other than r_i's own
    must offer.
    """
    n = len(frame.distance)
    tol = tolerance * d_u
    # The pairs come from the robots within reach: sort them first (nearest first, the
    # others last) and keep as many columns as the fullest row needs.
    near_all = frame.valid & (frame.distance <= reach * d_u)
    m = max(int(near_all.sum(axis=1).max(initial=0)), 2)
    order = np.argsort(np.where(near_all, frame.distance, np.inf), axis=1, kind="stable")[:, :m]
    near = near_all[np.arange(n)[:, None], order]
    positions = frame.positions[np.arange(n)[:, None], order]
    a, b = _slot_pairs(m)
    # The pairs of two robots within reach, as one flat list; of them, the lattice edges
    # make sites (M,). (Flat, not (N, P): most rows have fewer robots within reach than
    # the fullest one.)
    both = near[:, a] & near[:, b]  # (N, P)
    owner, pair = both.nonzero()
    za, zb = positions[owner, a[pair]], positions[owner, b[pair]]
    edge = zb - za
    length = np.abs(edge)
    is_edge = np.abs(length - d_u) <= tol
    owner, pair = owner[is_edge], pair[is_edge]
    za, zb, e, length = za[is_edge], zb[is_edge], edge[is_edge], length[is_edge]
    edge_ok = np.zeros(both.shape, dtype=bool)
    edge_ok[owner, pair] = True
    midpoint = 0.5 * (za + zb)
    normal = 1j * e / length
    normal = np.where((midpoint * np.conj(normal)).real > 0, -normal, normal)  # r_i's side
    site = midpoint + (0.5 * SQRT3 * d_u) * normal  # ALGORITHM-1's fixed point for the pair
    # Squared distances from each site to every robot its owner sees (M, K); hidden: far.
    others = frame.positions[owner]
    gap2 = np.square(others.real - site.real[:, None])
    gap2 += np.square(others.imag - site.imag[:, None])
    gap2[~frame.valid[owner]] = np.inf
    lo, hi = (d_u - tol) ** 2, (d_u + tol) ** 2
    score = np.minimum(((gap2 >= lo) & (gap2 <= hi)).sum(axis=1), MAX_CONFIGURATIONS)
    nearest_other2 = gap2.min(axis=1)
    own2 = np.square(site.real) + np.square(site.imag)
    eligible = (nearest_other2 >= lo) & (own2 < nearest_other2)
    current = np.minimum(
        (frame.valid & (np.abs(frame.distance - d_u) <= tol)).sum(axis=1), MAX_CONFIGURATIONS
    )
    # Per robot: the most configurations, then the nearest site; near-ties by the fixed
    # order on directions (``pick_least``), so that no choice depends on the slot order.
    # |site| <= (reach + 1)·d_u, so one configuration outweighs any difference in distance.
    cost = np.full(edge_ok.shape, np.inf)
    cost[owner, pair] = np.sqrt(own2) - (2.0 * (reach + 1.0) * d_u) * score
    key = np.full(edge_ok.shape, tie_key(np.zeros(1))[0])  # where there is no site: angle 0
    key[owner, pair] = tie_key(np.arctan2(site.imag, site.real))
    allowed = np.zeros(edge_ok.shape, dtype=bool)
    allowed[owner, pair] = eligible
    best, found = pick_least(cost, allowed, key, TIE * d_u)
    rows = np.arange(n)
    index = np.zeros(edge_ok.shape, dtype=np.intp)  # pair -> its place in the flat list
    index[owner, pair] = np.arange(len(owner))
    chosen = index[rows, best]
    best_score = np.where(found, score[chosen] if len(owner) else 0, 0)
    best_site = np.where(found, site[chosen] if len(owner) else 0j, 0j)
    own = np.abs(best_site) < OWN_SITE * d_u
    ok = found & np.where(own, best_score >= current, best_score >= current + gain)
    target = phi_interaction(positions[rows, a[best]], positions[rows, b[best]], 0.0, d_u, 1.0 + 0j)
    s1, s2 = order[rows, a[best]], order[rows, b[best]]
    return Sites(ok, target, s1.astype(np.intp), s2.astype(np.intp), best_score, current)
