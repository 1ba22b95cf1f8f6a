"""Team partition (paper §4.2, Fig. 5): passageways in the lidar ring and the favourite one.

A robot that sees an obstacle within SB in its forward field finds the passageways s_j of
its lidar ring, takes the one of largest |f_j| = w_j/d_j (eq. 8), and runs the sector rule
(``maintenance.sector_rule``) with A(|f|max) in place of A(G).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from baselines.lee_chong.geometry import (
    BoolArray,
    ComplexArray,
    FloatArray,
    IntArray,
    tie_key,
    unit_or,
)


class Passageways(NamedTuple):
    """The passageways of each robot's lidar ring, and the favourite one.

    Per robot (N,): ``obstacle_ahead`` and ``direction``. Per robot with an obstacle ahead
    (M,): ``ahead_rows``, ``found`` and ``favourite``. Per passageway (R,): ``owner``,
    ``width``, ``distance``, ``magnitude`` and ``center``.
    """

    obstacle_ahead: BoolArray
    """(N,) an obstacle within SB in the forward field."""
    direction: ComplexArray
    """(N,) unit direction of f_max in the robot's frame: G where no obstacle is ahead, the
    most open forward ray where no passageway is found."""
    ahead_rows: IntArray
    """(M,) the robots with an obstacle ahead."""
    found: BoolArray
    """(M,) whether each of them found a passageway."""
    favourite: IntArray
    """(M,) its favourite passageway, an index into the per-passageway arrays (0 if none)."""
    owner: IntArray
    """(R,) whose passageway: an index into ``ahead_rows``."""
    width: FloatArray
    """(R,) w_j, the distance between its two bounding points."""
    distance: FloatArray
    """(R,) d_j, the distance from p_i to their midpoint."""
    magnitude: FloatArray
    """(R,) |f_j| = w_j/d_j (eq. 8)."""
    center: ComplexArray
    """(R,) the midpoint, in its owner's goal frame (G = +x)."""


@functools.lru_cache(maxsize=8)
def _ray_tables(n_rays: int) -> tuple[ComplexArray, ComplexArray]:
    """Unit directions of the L lidar rays (robot frame), and of a ring rolled so that ray
    L/2 points along +x (the goal frame)."""
    step = 2 * math.pi / n_rays
    ray = np.exp(1j * step * np.arange(n_rays))
    rolled = np.exp(1j * step * (np.arange(n_rays) - n_rays // 2))
    ray.setflags(write=False)
    rolled.setflags(write=False)
    return ray, rolled


@functools.lru_cache(maxsize=8)
def _roll_table(n_rays: int) -> IntArray:
    """Row s: the ray indices of a ring rolled by s, (s + j) mod L (one lookup per robot
    replaces an (N, L) integer modulo)."""
    j = np.arange(n_rays)
    table = (j[:, None] + j[None, :]) % n_rays
    table.setflags(write=False)
    return table


def _obstacle_ahead(
    blocked: BoolArray,
    goal: ComplexArray,
    ray: ComplexArray,
    cos_forward: float,
    lidar: FloatArray | None = None,
    half_width: float | None = None,
) -> BoolArray:
    """(N,) whether a blocked ray lies within the forward field (cos of its angle to G at
    least ``cos_forward``) and, if ``half_width`` is given, its hit point lies within
    ``half_width`` of the line through p_i along G (``lidar`` gives the ranges)."""
    obstacle_ahead = np.zeros(len(blocked), dtype=bool)
    # Only robots with some obstacle within SB can have one ahead: the forward field is
    # computed for those alone (most robots, most of the time, see no obstacle at all).
    seeing = np.nonzero(blocked.any(axis=1))[0]
    if len(seeing):
        relative = ray[None, :] * np.conj(goal[seeing])[:, None]  # ray directions, G = +x
        forward = relative.real >= cos_forward
        if half_width is not None and lidar is not None:
            forward &= lidar[seeing] * np.abs(relative.imag) <= half_width
        obstacle_ahead[seeing] = (forward & blocked[seeing]).any(axis=1)
    return obstacle_ahead


def _goal_frame_rings(
    lidar: FloatArray, rows: IntArray, goal: ComplexArray, sb: float
) -> tuple[FloatArray, ComplexArray]:
    """The rings of ``rows`` (M, L), ``goal`` their G, each rolled so that the ray nearest
    G sits in the middle, with ranges clipped to [0, SB] and ray directions in the goal
    frame (G = +x): the forward field is then a contiguous block of indices, and runs of
    free rays never wrap."""
    n_rays = lidar.shape[1]
    step = 2 * math.pi / n_rays
    _, rolled = _ray_tables(n_rays)
    goal_angle = np.angle(goal)
    shift = np.rint(goal_angle / step).astype(np.intp)
    order = _roll_table(n_rays)[(shift - n_rays // 2) % n_rays]
    ranges = lidar[rows[:, None], order].clip(0.0, sb)  # = take_along_axis(lidar[rows], order)
    # Ray j of the rolled ring points at (j - L/2)·step - δ from G, δ = G's angle off its ray.
    directions = rolled[None, :] * np.exp(-1j * (goal_angle - shift * step))[:, None]
    return ranges, directions


def _gaps_in_field(
    ranges: FloatArray, directions: ComplexArray, field: BoolArray, free: BoolArray, sb: float
) -> tuple[IntArray, IntArray, FloatArray, ComplexArray, BoolArray]:
    """The runs of free rays inside ``field`` (rays of a ring already rolled so the field is
    contiguous; ``directions`` their unit directions), with their bounding points. Returns
    (owner row, rank of the run in its row, width, centre, closed by obstacles on both
    sides) per run."""
    n_rays = ranges.shape[1]
    open_ = field & free
    starts = open_.copy()
    starts[:, 1:] &= ~open_[:, :-1]
    ends = open_.copy()
    ends[:, :-1] &= ~open_[:, 1:]
    owner, first = starts.nonzero()  # row-major: runs come in the same order in both
    last = ends.nonzero()[1]
    # A run's rank in its row: its place in the list minus that of its row's first run.
    rank = np.arange(len(owner)) - owner.searchsorted(owner)
    # Both sides of every run at once, with flat indices into the rows (1-D gathers are the
    # cheapest): the run is closed by the obstacle on the next ray out if there is one (a
    # hit point); else by the SB edge on its outermost free ray ("an obstacle and the SB
    # edge"). The right (clockwise) side comes first, then the left side.
    row_start = np.concatenate([owner, owner]) * n_rays
    edge = row_start + np.concatenate([first, last])
    out = row_start + np.concatenate([first - 1, last + 1]) % n_rays
    hit = ~free.ravel()[out]
    directions_flat = directions.ravel()
    p_hit = ranges.ravel()[out] * directions_flat[out]
    right, left = np.split(np.where(hit, p_hit, sb * directions_flat[edge]), 2)
    hit_right, hit_left = np.split(hit, 2)
    return owner, rank, np.abs(left - right), 0.5 * (left + right), hit_right & hit_left


def _all_gaps(
    ranges: FloatArray,
    directions: ComplexArray,
    forward: BoolArray,
    free: BoolArray,
    sb: float,
    bounded_only: bool = False,
) -> tuple[IntArray, IntArray, FloatArray, ComplexArray]:
    """``_gaps_in_field`` of the forward field; rows with no forward passageway search the
    whole ring (a robot facing a wall turns to the side).

    ``bounded_only``: a row with a forward run closed by obstacles on both sides keeps only
    such runs; a row without one keeps all its runs (the default rule)."""
    owner, rank, width, center, bounded = _gaps_in_field(ranges, directions, forward, free, sb)
    if bounded_only and len(owner):
        has_bounded = np.zeros(len(ranges), dtype=bool)
        has_bounded[owner[bounded]] = True
        keep = bounded | ~has_bounded[owner]
        # Ranks stay unique within a row, which is all ``_favourites`` needs of them.
        owner, rank, width, center = owner[keep], rank[keep], width[keep], center[keep]
    has_forward = np.zeros(len(ranges), dtype=bool)
    has_forward[owner] = True
    if not has_forward.all():
        walled = np.flatnonzero(~has_forward)
        ring = np.ones((len(walled), ranges.shape[1]), dtype=bool)
        ring_owner, ring_rank, ring_width, ring_center, _ = _gaps_in_field(
            ranges[walled], directions[walled], ring, free[walled], sb
        )
        owner = np.concatenate([owner, walled[ring_owner]])
        rank = np.concatenate([rank, ring_rank])
        width = np.concatenate([width, ring_width])
        center = np.concatenate([center, ring_center])
    return owner, rank, width, center


def _favourites(
    owner: IntArray,
    rank: IntArray,
    magnitude: FloatArray,
    center: ComplexArray,
    n_rows: int,
    n_rays: int,
) -> tuple[BoolArray, IntArray]:
    """Per row, whether it has a passageway and the index of the one of largest |f_j|
    (0 where none). Near-ties (mirror-image gaps, within 1e-5 relative) go by the fixed
    angular order of ``tie_key``, which float noise cannot flip."""
    # A dense (rows, runs) table: a ring of L rays holds at most L/2 + 1 runs.
    n_runs = n_rays // 2 + 1
    table = np.full((n_rows, n_runs), -np.inf)
    table[owner, rank] = magnitude
    order_key = np.full((n_rows, n_runs), np.inf)
    order_key[owner, rank] = tie_key(np.angle(center))
    best_magnitude = table.max(axis=1)
    found = np.isfinite(best_magnitude)
    near = table >= best_magnitude[:, None] * (1 - 1e-5)
    best = np.where(near, order_key, np.inf).argmin(axis=1)
    lookup = np.full((n_rows, n_runs), -1, dtype=np.intp)
    lookup[owner, rank] = np.arange(len(owner))
    favourite = lookup[np.arange(n_rows), best]
    found &= favourite >= 0
    return found, np.where(found, favourite, 0)


def _nothing_ahead(obstacle_ahead: BoolArray, direction: ComplexArray) -> Passageways:
    """The result when no robot has an obstacle ahead: no rows, no passageways."""
    no_int, no_float = np.zeros(0, dtype=np.intp), np.zeros(0)
    no_bool, no_complex = np.zeros(0, dtype=bool), np.zeros(0, dtype=np.complex128)
    return Passageways(
        obstacle_ahead,
        direction,
        no_int,
        no_bool,
        no_int,
        no_int,
        no_float,
        no_float,
        no_float,
        no_complex,
    )


def find_passageways(
    lidar: FloatArray,
    goal: ComplexArray,
    sensing_radius: float,
    forward_half_angle: float,
    free_fraction: float,
    trigger_half_angle: float | None = None,
    bounds: str = "obstacle_or_edge",
    trigger_half_width: float | None = None,
    trigger_range: float | None = None,
    favourite_by: str = "magnitude",
) -> Passageways:
    """Passageways from the lidar ring (paper §4.2, Fig. 5), vectorised over robots.

    ``lidar`` (N, L) ranges, ray k at angle 2πk/L in the robot's frame; ``goal`` (N,) unit
    complex G. A ray is *free* when its range is at least ``free_fraction``·SB (1: no
    obstacle within SB) and *blocked* when an obstacle is within SB. A passageway s_j is a
    maximal run of free rays in the forward field (rays within ``forward_half_angle``
    radians of G), bounded on each side by the hit point of the next ray out when that ray
    is not free, else by the SB point of the run's outermost ray: a gap between two
    obstacles, or between an obstacle and the SB edge. Its width w_j is the distance
    between the two bounding points (shortened by SB, as the paper notes), d_j the distance
    from p_i to their midpoint, and |f_j| = w_j/d_j (eq. 8), pointing at the midpoint. The
    favourite has the largest |f_j| (near-ties by a fixed angular order that prefers the
    clockwise one of a mirror pair).

    If the forward field holds no passageway, the whole ring is searched; if there is none
    at all, ``direction`` is the most open forward ray and ``found`` is False.

    ``trigger_half_angle`` (radians; None: ``forward_half_angle``): an obstacle triggers
    partition (``obstacle_ahead``) when a blocked ray lies within it of G; a narrow cone
    reads "an obstacle in its path". ``trigger_half_width`` (a length; None: no limit)
    narrows the trigger further to hit points within that distance of the line through
    p_i along G: the strip the robot would sweep. ``trigger_range`` (a length; None: SB)
    counts only obstacles nearer than that for the trigger; passageways are still measured
    over the whole SB. ``favourite_by="width"`` picks the favourite of largest w_j instead
    of largest |f_j| (§5: "their favorite passageway |f_j|max with the largest width").
    ``bounds="obstacles"``: a robot whose forward field holds a run closed by obstacles on
    both sides ("bounded") considers only those; one without any keeps the runs closed by
    the SB edge too (the default rule above).
    """
    if bounds not in ("obstacle_or_edge", "obstacles"):
        raise ValueError(f"bounds must be 'obstacle_or_edge' or 'obstacles', got {bounds!r}")
    if favourite_by not in ("magnitude", "width"):
        raise ValueError(f"favourite_by must be 'magnitude' or 'width', got {favourite_by!r}")
    sb = sensing_radius
    cos_forward = math.cos(forward_half_angle) - 1e-9
    obstacle_ahead = _triggered(
        lidar, goal, sb, cos_forward, trigger_half_angle, trigger_half_width, trigger_range
    )
    if not obstacle_ahead.any():  # every robot keeps G
        return _nothing_ahead(obstacle_ahead, goal.copy())
    return _passageways_ahead(
        lidar, goal, obstacle_ahead, sb, cos_forward, free_fraction, bounds, favourite_by
    )


def _triggered(
    lidar: FloatArray,
    goal: ComplexArray,
    sb: float,
    cos_forward: float,
    trigger_half_angle: float | None,
    trigger_half_width: float | None,
    trigger_range: float | None,
) -> BoolArray:
    """(N,) ``obstacle_ahead`` of ``find_passageways``: a ray blocked nearer than
    ``trigger_range`` (SB if None) within ``trigger_half_angle`` of G (the forward field's
    cosine ``cos_forward`` if None) and, if ``trigger_half_width`` is given, within that
    distance of the line through p_i along G."""
    eps = 1e-6 * sb
    ray, _ = _ray_tables(lidar.shape[1])
    cos_trigger = cos_forward if trigger_half_angle is None else math.cos(trigger_half_angle) - 1e-9
    near = sb if trigger_range is None else min(trigger_range, sb)
    return _obstacle_ahead(lidar < near - eps, goal, ray, cos_trigger, lidar, trigger_half_width)


def _passageways_ahead(
    lidar: FloatArray,
    goal: ComplexArray,
    obstacle_ahead: BoolArray,
    sb: float,
    cos_forward: float,
    free_fraction: float,
    bounds: str,
    favourite_by: str,
) -> Passageways:
    """``find_passageways`` where some robot has an obstacle ahead: the passageways and
    the favourite of those robots (the others keep G)."""
    n_rays = lidar.shape[1]
    eps = 1e-6 * sb
    ahead_rows = obstacle_ahead.nonzero()[0]
    goal_ahead = goal[ahead_rows]
    ranges, ray_directions = _goal_frame_rings(lidar, ahead_rows, goal_ahead, sb)
    forward = ray_directions.real >= cos_forward
    free = ranges >= free_fraction * sb - eps
    owner, rank, width, center = _all_gaps(
        ranges, ray_directions, forward, free, sb, bounded_only=bounds == "obstacles"
    )
    distance = np.abs(center)
    magnitude = width / np.maximum(distance, eps)
    key = magnitude if favourite_by == "magnitude" else width
    found, favourite = _favourites(owner, rank, key, center, len(ahead_rows), n_rays)
    heading = _headings(ranges, ray_directions, forward, found, favourite, center, eps)
    direction = goal.copy()
    direction[ahead_rows] = heading * goal_ahead
    return Passageways(
        obstacle_ahead,
        direction,
        ahead_rows,
        found,
        favourite,
        owner,
        width,
        distance,
        magnitude,
        center,
    )


def _headings(
    ranges: FloatArray,
    ray_directions: ComplexArray,
    forward: BoolArray,
    found: BoolArray,
    favourite: IntArray,
    center: ComplexArray,
    eps: float,
) -> ComplexArray:
    """(M,) the unit direction of f_max of each row in its goal frame: toward the centre of
    its favourite passageway, or where none is found the most open forward ray (ties: the
    one closest to G)."""
    open_key = np.where(forward, ranges + 1e-6 * ray_directions.real, -np.inf)
    heading = ray_directions[np.arange(len(ranges)), open_key.argmax(axis=1)]
    if len(center):
        heading = np.where(found, unit_or(center[favourite], heading, eps), heading)
    return heading
