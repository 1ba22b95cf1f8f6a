"""Polygon obstacles, static and moving, and the vectorised geometry the world uses each step.

The paper models "an obstacle with an even surface" as "a polygon-typed object with finite
dimensions" (Lee & Chong 2008, §2); Fig. 9 adds one continuously moving obstacle. Here an
``Obstacle`` is a simple polygon plus an optional ``Patrol`` (a back-and-forth translation),
and an ``ObstacleField`` holds all obstacles at one instant as flat edge arrays, so that the
per-step queries (lidar, motion cutting, push-out, containment, clearance) run as numpy array
operations over (robot, edge) pairs with no Python loop over robots or rays.

Every query first culls with axis-aligned bounding boxes: a (P, N) obstacle-by-robot box
test, expanded to a list of (robot, edge) pairs, refined per edge, and reduced back per
robot over the pairs (which stay sorted by robot). Robots far from every obstacle cost only
the box test. At the sizes used for training (10-100 robots) numpy's per-call overhead
dominates, so the kernels keep the number of numpy calls down: boxes and other per-field
constants are computed once per field position, not per call, and small inputs take
dense paths with fewer calls that give the same pairs in the same order.

Conventions: polygons are stored counter-clockwise, so the interior lies to the left of
each edge ``a -> b`` and the outward normal is ``(e_y, -e_x) / |e|`` with ``e = b - a``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from swarm_env.checks import as_float, as_pair, not_real, real_array

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

# Slack on the edge parameter u in [0, 1]: a ray or move through a vertex must be seen by at
# least one of the two edges meeting there despite rounding (u = -1e-17 on one, 1 + 1e-17 on
# the other would otherwise slip through).
_EDGE_PARAM_SLACK = 1e-9
# Points closer than this to a boundary are "on" it: not strictly inside (``contains``), and a
# move starting this close to an edge and heading in is still stopped (``cut_motion``).
_BOUNDARY_EPS = 1e-10
# Rounds of ``push_out``: a point pushed out of one obstacle may land in another.
_PUSH_ITERATIONS = 4
# Up to this many (robot, edge) combinations, lidar lists its candidate pairs from a dense
# (edge, robot) mask instead of expanding sparse (robot, obstacle) pairs; and lidar's
# per-robot minimum uses a dense stack of up to this many float64s (_min_per_robot). At
# 10-100 robots numpy's per-call overhead, not the array size, is the cost. The results
# are the same either way.
_DENSE_PAIRS = 4096
_DENSE_STACK = 32768


# ------------------------------------------------------------------------------------------
# Obstacle model
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Patrol:
    """Back-and-forth motion of a moving obstacle: its offset goes from `start` to `end`
    and back (triangle wave) at `speed` world units per step.

    Attributes:
        start: offset (x, y) added to the obstacle's vertices at step 0.
        end: offset at half a period, where the motion turns back.
        speed: distance travelled per step, > 0.
    """

    start: tuple[float, float]
    end: tuple[float, float]
    speed: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", as_pair("Patrol.start", self.start))
        object.__setattr__(self, "end", as_pair("Patrol.end", self.end))
        object.__setattr__(self, "speed", as_float("Patrol.speed", self.speed, gt=0))

    @property
    def length(self) -> float:
        """Distance from `start` to `end`."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    def offset(self, t: int | float) -> FloatArray:
        """The (2,) offset at step `t`; ``offset(0) == start`` and ``end`` is reached after
        ``length / speed`` steps."""
        start = np.array(self.start, dtype=np.float64)
        length = self.length
        if length == 0.0:
            return start
        travelled = (self.speed * float(t)) % (2.0 * length)
        # Triangle wave: out along the segment for the first half period, back for the second.
        fraction = (
            travelled / length if travelled <= length else (2.0 * length - travelled) / length
        )
        return start + fraction * (np.array(self.end, dtype=np.float64) - start)


def _signed_area(vertices: FloatArray) -> float:
    """Shoelace signed area: > 0 for a counter-clockwise ring."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _validate_polygon(vertices: Any) -> FloatArray:
    """Check a vertex ring and return it as a read-only, counter-clockwise (M, 2) array."""
    # Real numbers only (swarm_env.checks' rule): bools are no coordinates, and complex
    # values would lose their imaginary part in the conversion.
    raw = real_array(vertices)
    if raw is None:
        raise ValueError(f"Obstacle vertices must be real numbers, got {not_real(vertices)}")
    ring = np.array(raw, dtype=np.float64)  # a copy: the caller's array stays its own
    if ring.ndim != 2 or ring.shape[1] != 2:
        raise ValueError(f"Obstacle vertices must have shape (M, 2), got shape {ring.shape}")
    if not np.all(np.isfinite(ring)):
        raise ValueError("Obstacle vertices must be finite (found NaN or inf)")
    if len(ring) > 0:
        # Drop a repeated closing vertex and consecutive duplicates: zero-length edges would
        # divide by zero in the kernels and carry no geometry.
        ring = ring[np.any(ring != np.roll(ring, 1, axis=0), axis=1)]
    if len(ring) < 3:
        raise ValueError(f"Obstacle needs at least 3 distinct vertices, got {len(ring)}")
    polygon = shapely.Polygon(ring)
    if not polygon.is_valid:
        raise ValueError(
            "Obstacle polygon must be simple (non-self-intersecting) with nonzero area: "
            f"{shapely.is_valid_reason(polygon)}"
        )
    area = _signed_area(ring)
    scale = float(np.ptp(ring, axis=0).max())
    if abs(area) <= 1e-12 * scale * scale:
        raise ValueError(f"Obstacle polygon has zero area (signed area {area!r})")
    if area < 0:
        ring = ring[::-1].copy()  # store counter-clockwise: interior on the left of each edge
    ring.setflags(write=False)
    return ring


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A simple polygon obstacle, static or moving.

    Attributes:
        vertices: (M, 2) float64 vertices in the world frame at offset 0, stored
            counter-clockwise (clockwise input is reversed) and read-only. A repeated
            closing vertex is dropped.
        motion: a ``Patrol`` for a moving obstacle (Fig. 9), or None for a static one. A
            moving obstacle's vertices at step t are ``vertices + motion.offset(t)``.

    Raises:
        ValueError: fewer than 3 distinct vertices, non-finite values, a self-intersecting
            ring or zero area; or `motion` not a ``Patrol``.

    Equality and hashing compare the vertex values and the motion, so obstacles can be
    dict keys and compared in tests; pickling re-runs the validation.
    """

    vertices: FloatArray
    motion: Patrol | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _validate_polygon(self.vertices))
        if self.motion is not None and not isinstance(self.motion, Patrol):
            raise ValueError(
                f"Obstacle.motion must be a Patrol or None, got {type(self.motion).__name__}"
            )

    @classmethod
    def rectangle(
        cls, xmin: float, xmax: float, ymin: float, ymax: float, motion: Patrol | None = None
    ) -> Obstacle:
        """An axis-aligned rectangle [xmin, xmax] x [ymin, ymax]."""
        return cls(
            np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], dtype=np.float64),
            motion,
        )

    @property
    def moving(self) -> bool:
        """True if the obstacle has a motion."""
        return self.motion is not None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Obstacle):
            return NotImplemented
        return self.motion == other.motion and np.array_equal(self.vertices, other.vertices)

    def __hash__(self) -> int:
        return hash((self.vertices.shape, self.vertices.tobytes(), self.motion))

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through __init__ so the copy's vertices are validated and read-only again
        # (unpickled arrays come back writable).
        return (type(self), (np.array(self.vertices), self.motion))


# ------------------------------------------------------------------------------------------
# Obstacle field: flat edge arrays and the vectorised kernels
# ------------------------------------------------------------------------------------------
def _group_starts(sorted_ids: IntArray) -> IntArray:
    """Indices where a run of equal ids begins in a sorted id array (non-empty)."""
    change = np.empty(len(sorted_ids), dtype=bool)
    change[0] = True
    np.not_equal(sorted_ids[1:], sorted_ids[:-1], out=change[1:])
    return np.flatnonzero(change)


def _segment_min_rows(values: FloatArray, sorted_ids: IntArray) -> tuple[IntArray, FloatArray]:
    """Row-wise minimum of `values` (Q, L) over runs of equal ids in `sorted_ids` (Q,).

    Returns the first row index of each run and the (G, L) minima. Most robots meet only one
    or two edges, and ``np.minimum.reduceat(axis=0)`` pays a per-run cost that dominates at
    large N; folding in the k-th row of every run at once costs a few calls per rank
    instead. With few runs or long runs, reduceat is used.
    """
    starts = _group_starts(sorted_ids)
    sizes = np.diff(np.append(starts, len(sorted_ids)))
    longest = int(sizes.max())
    if len(starts) < 256 or longest > 8:
        return starts, np.minimum.reduceat(values, starts, axis=0)
    result = values[starts]
    for k in range(1, longest):
        runs = np.flatnonzero(sizes > k)
        result[runs] = np.minimum(result[runs], values[starts[runs] + k])
    return starts, result


def _min_per_robot(values: FloatArray, robot: IntArray, n: int, cap: float) -> FloatArray:
    """(n, L): row i is min(cap, the minimum of the rows of `values` (Q, L) belonging to
    robot i), or `cap` for a robot with no rows; `robot` (Q,) is sorted. `values` must not
    be NaN and `cap` must be > 0 (so folding `cap` in first or last gives the same bits).

    Each robot has only a few rows (the edges in range that face it), so when small enough
    the rows are scattered into a (K, n, L) stack, the k-th row of each robot in layer k and
    inf elsewhere, and reduced over the layers (after `cap`) in one call: several numpy
    calls cheaper than ``_segment_min_rows`` at 10-100 robots. Each robot's rows are still
    folded in order. Larger stacks use ``_segment_min_rows``.
    """
    n_cols = values.shape[1]
    # Rank of each row within its robot's run: its index minus that of the run's first row.
    rank = np.arange(len(robot)) - np.searchsorted(robot, robot)
    layers = int(rank.max()) + 1
    if layers * n * n_cols <= _DENSE_STACK:
        stack = np.full((layers, n, n_cols), np.inf)
        stack[rank, robot] = values
        return stack.min(axis=0, initial=cap)
    out = np.full((n, n_cols), cap)
    rows, first = _segment_min_rows(values, robot)
    out[robot[rows]] = np.minimum(first, cap)
    return out


class ObstacleField:
    """The obstacles at one instant, as flat edge arrays for vectorised queries.

    Edge k runs from ``a[k]`` to ``b[k]``; the edges of obstacle p are contiguous. Moving an
    obstacle only translates its edges, so edge vectors, lengths and normals are computed
    once; ``update`` rewrites the endpoints and bounding boxes of the moving obstacles only.

    Args:
        obstacles: the obstacles (may be empty: every query then returns the obstacle-free
            answer at almost no cost). The field starts at step 0.
    """

    def __init__(self, obstacles: Sequence[Obstacle]) -> None:
        self._obstacles: tuple[Obstacle, ...] = tuple(obstacles)
        for k, obstacle in enumerate(self._obstacles):
            if not isinstance(obstacle, Obstacle):
                raise ValueError(
                    f"ObstacleField needs Obstacle objects; item {k} is {type(obstacle).__name__}"
                )
        counts = [len(o.vertices) for o in self._obstacles]
        self._n_edges: IntArray = np.asarray(counts, dtype=np.intp)
        self._edge_start: IntArray = np.cumsum(self._n_edges) - self._n_edges
        self._init_base()
        self._init_edges()
        self._init_vertices()
        self._init_edge_table()
        # Current endpoints and boxes (static ones never change after this).
        self._a: FloatArray = self._base_a.copy()
        self._b: FloatArray = self._base_b.copy()
        self._lo: FloatArray = self._base_lo.copy()
        self._hi: FloatArray = self._base_hi.copy()
        # Boxes derived from the current positions, computed on first use and dropped by
        # update() when obstacles move: obstacle boxes grown by a pad, per pad (see
        # _grown_boxes), and cut_motion's edge boxes (see _edge_boxes).
        self._grown: dict[float, tuple[FloatArray, FloatArray]] = {}
        self._edge_box: tuple[FloatArray, FloatArray] | None = None
        # lidar's ray-edge denominators for the last shared ray directions (_ray_denominators).
        self._ray_key: tuple[tuple[int, ...], bytes] | None = None
        self._ray_denom: FloatArray = np.zeros((0, 0))
        self._moving: tuple[int, ...] = tuple(k for k, o in enumerate(self._obstacles) if o.moving)
        self.update(0)

    def _init_base(self) -> None:
        """The edges' endpoints and the obstacles' bounding boxes at offset 0."""
        if self._obstacles:
            base_a = np.concatenate([o.vertices for o in self._obstacles])
            base_b = np.concatenate([np.roll(o.vertices, -1, axis=0) for o in self._obstacles])
            base_lo = np.array([o.vertices.min(axis=0) for o in self._obstacles])
            base_hi = np.array([o.vertices.max(axis=0) for o in self._obstacles])
        else:
            base_a = base_b = np.zeros((0, 2))
            base_lo = base_hi = np.zeros((0, 2))
        self._base_a: FloatArray = base_a
        self._base_b: FloatArray = base_b
        self._base_lo: FloatArray = base_lo
        self._base_hi: FloatArray = base_hi

    def _init_edges(self) -> None:
        """Translation-invariant per-edge data, computed once."""
        self._e: FloatArray = self._base_b - self._base_a
        self._elen2: FloatArray = np.einsum("ij,ij->i", self._e, self._e)
        self._normal: FloatArray = (
            np.column_stack((self._e[:, 1], -self._e[:, 0])) / np.sqrt(self._elen2)[:, None]
        )
        # The per-call kernels below gather single coordinates per (robot, edge) pair: 1-D
        # contiguous copies gather faster than columns of the (E, 2) arrays, and the values
        # (hence every result) are the same.
        self._ex: FloatArray = np.ascontiguousarray(self._e[:, 0])
        self._ey: FloatArray = np.ascontiguousarray(self._e[:, 1])
        self._neg_elen2: FloatArray = -self._elen2
        # lidar's "origin on the outer side of the edge's line" tolerance, per edge.
        self._outside_tol: FloatArray = _BOUNDARY_EPS * np.sqrt(self._elen2)
        # Obstacle index of each edge, to lift (P, N) box tests to (E, N).
        self._owner: IntArray = np.repeat(
            np.arange(len(self._obstacles), dtype=np.intp), self._n_edges
        )

    def _init_vertices(self) -> None:
        """Per vertex (the start of edge k, where edge prev(k) ends): the next edge, whether
        the vertex is reflex, and its miter offset (n_prev + n_k) / (1 + n_prev . n_k), a
        point at distance 1 from both edge lines on the outside (used by push_out)."""
        index = np.arange(len(self._base_a), dtype=np.intp)
        owner_start = np.repeat(self._edge_start, self._n_edges)
        owner_count = np.repeat(self._n_edges, self._n_edges)
        self._next_edge: IntArray = owner_start + (index - owner_start + 1) % owner_count
        prev_edge = owner_start + (index - owner_start - 1) % owner_count
        e_prev = self._e[prev_edge]
        self._reflex: BoolArray = (e_prev[:, 0] * self._e[:, 1] - e_prev[:, 1] * self._e[:, 0]) < 0
        n_sum = self._normal[prev_edge] + self._normal
        n_dot = np.einsum("ij,ij->i", self._normal[prev_edge], self._normal)
        with np.errstate(divide="ignore", invalid="ignore"):
            # 1 + n.n > 0 at every reflex vertex (the turn is less than 180°).
            self._miter: FloatArray = n_sum / (1.0 + n_dot)[:, None]

    def _init_edge_table(self) -> None:
        """Edges of each obstacle as a (P, max edges) table padded with -1, for _expand; not
        built if padding would more than double it (one large polygon among small ones)."""
        longest = int(self._n_edges.max()) if self._obstacles else 0
        self._edge_table: IntArray | None = None
        self._edge_table_valid: BoolArray = np.zeros((0, 0), dtype=bool)
        if self._obstacles and len(self._obstacles) * longest <= 2 * len(self._base_a):
            column = np.arange(longest, dtype=np.intp)
            self._edge_table_valid = column < self._n_edges[:, None]
            self._edge_table = np.where(
                self._edge_table_valid, self._edge_start[:, None] + column, -1
            )

    # ---- state -----------------------------------------------------------------------------
    @property
    def has_moving(self) -> bool:
        """Whether any obstacle moves (else ``update`` never changes the field)."""
        return bool(self._moving)

    def update(self, t: int | float) -> None:
        """Move the moving obstacles to step `t` (static edges are left untouched)."""
        for k in self._moving:
            motion = self._obstacles[k].motion
            assert motion is not None  # _moving lists only obstacles with a motion
            offset = motion.offset(t)
            edges = slice(self._edge_start[k], self._edge_start[k] + self._n_edges[k])
            np.add(self._base_a[edges], offset, out=self._a[edges])
            np.add(self._base_b[edges], offset, out=self._b[edges])
            self._lo[k] = self._base_lo[k] + offset
            self._hi[k] = self._base_hi[k] + offset
        if self._moving:
            self._grown.clear()
            self._edge_box = None

    @property
    def polygons(self) -> list[FloatArray]:
        """Current (M, 2) counter-clockwise vertices of each obstacle (copies)."""
        return [
            self._a[s : s + n].copy()
            for s, n in zip(self._edge_start.tolist(), self._n_edges.tolist(), strict=True)
        ]

    # ---- culling helpers -------------------------------------------------------------------
    def _grown_boxes(self, pad: float) -> tuple[FloatArray, FloatArray]:
        """Lower and upper corners of the obstacle boxes grown by `pad`, each (2, P, 1):
        (axis, obstacle, 1), contiguous.

        Each query grows the boxes by its own fixed pad (lidar by the sensing range,
        cut_motion by _BOUNDARY_EPS, contains and push_out by 0), so the grown boxes are
        computed once per pad and obstacle position (``update`` drops them when obstacles
        move) instead of on every call, where they would dominate the cost of a query at 10 robots.
        """
        grown = self._grown.get(pad)
        if grown is None:
            if len(self._grown) >= 8:  # a caller varying the pad must not grow this forever
                self._grown.clear()
            grown = (
                np.ascontiguousarray((self._lo - pad).T)[:, :, None],
                np.ascontiguousarray((self._hi + pad).T)[:, :, None],
            )
            self._grown[pad] = grown
        return grown

    def _box_mask(self, lo: FloatArray, hi: FloatArray, pad: float) -> BoolArray:
        """(P, N) bool: does the box [lo[i], hi[i]] overlap the box of obstacle p grown by
        `pad`?

        Both axes are compared in one call on (2, P, N) arrays (fewer calls matter at 10
        robots), on contiguous (2, N) copies of the coordinates so that numpy's inner loop
        runs over contiguous robots, not over the few obstacles or a strided column."""
        grown_lo, grown_hi = self._grown_boxes(pad)
        lo_t = np.ascontiguousarray(lo.T)
        hi_t = lo_t if hi is lo else np.ascontiguousarray(hi.T)
        overlap = grown_lo <= hi_t[:, None, :]
        overlap &= grown_hi >= lo_t[:, None, :]
        return overlap[0] & overlap[1]

    def _box_pairs(self, lo: FloatArray, hi: FloatArray, pad: float) -> tuple[IntArray, IntArray]:
        """(item, obstacle) pairs whose boxes [lo, hi] and obstacle box grown by `pad` overlap,
        sorted by item."""
        # np.nonzero lists the transpose's entries in row-major order: sorted by item.
        items, obstacles = np.nonzero(self._box_mask(lo, hi, pad).T)
        return items, obstacles

    def _edge_pairs(self, near: BoolArray) -> tuple[IntArray, IntArray]:
        """(item, edge) rows for every edge of every obstacle marked in the (P, N) mask `near`,
        sorted by item, then edge: the rows ``_box_pairs`` + ``_expand`` give."""
        if near.shape[1] * len(self._owner) <= _DENSE_PAIRS:
            # Few robots: lifting the mask to (E, N) and taking its nonzeros is two numpy
            # calls instead of the eight of the sparse expansion (edges of an obstacle are
            # contiguous and in obstacle order, so the row order is the same).
            item, edge = np.nonzero(near[self._owner].T)
            return item, edge
        item, obstacle = np.nonzero(near.T)
        pair, edge = self._expand(obstacle)
        return item[pair], edge

    def _edge_boxes(self) -> tuple[FloatArray, FloatArray]:
        """(E, 2) lower and upper corners of the edges' boxes grown by _BOUNDARY_EPS."""
        if self._edge_box is None:
            self._edge_box = (
                np.minimum(self._a, self._b) - _BOUNDARY_EPS,
                np.maximum(self._a, self._b) + _BOUNDARY_EPS,
            )
        return self._edge_box

    def _ray_denominators(self, directions: FloatArray) -> FloatArray:
        """(E, L) d x e for every edge and each of the (L, 2) ray directions shared by all
        robots. It depends on neither the robot nor the obstacles' positions, and the world
        keeps its rays for a whole episode, so it is tabulated once per set of directions
        and gathered per pair (the same products, so the same bits)."""
        key = (directions.shape, directions.tobytes())
        if key != self._ray_key:
            denom = directions[:, 0] * self._ey[:, None]
            denom -= directions[:, 1] * self._ex[:, None]
            self._ray_key, self._ray_denom = key, denom
        return self._ray_denom

    def _expand(self, obstacles: IntArray) -> tuple[IntArray, IntArray]:
        """Expand pairs to one row per edge of the pair's obstacle: (pair index, edge index).
        Rows of a pair are contiguous, so per-item order is kept."""
        counts = self._n_edges[obstacles]
        pair = np.repeat(np.arange(len(obstacles), dtype=np.intp), counts)
        if self._edge_table is not None:
            # Row p of the table lists obstacle p's edges, padded: a gather and a mask
            # instead of the cumsum arithmetic below (fewer numpy calls for few pairs).
            edge = self._edge_table[obstacles][self._edge_table_valid[obstacles]]
            return pair, edge
        first_row = np.cumsum(counts) - counts
        edge = np.arange(int(counts.sum()), dtype=np.intp) + np.repeat(
            self._edge_start[obstacles] - first_row, counts
        )
        return pair, edge

    def _parity(self, points: FloatArray, pair: IntArray, edge: IntArray) -> BoolArray:
        """Per pair: does the point lie inside the pair's polygon by the crossing-number rule?
        Boundary points may go either way; callers that need strictness check the distance."""
        px, py = points[:, 0], points[:, 1]
        a, b = self._a[edge], self._b[edge]
        straddles = (a[:, 1] > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        crossings = (straddles & (px < x_cross)).astype(np.intp)
        counts = np.add.reduceat(crossings, _group_starts(pair))
        return (counts & 1).astype(bool)

    def _segment_nearest(
        self, points: FloatArray, edge: IntArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Per row: squared distance from the point to the edge, the edge parameter u of the
        nearest point (clipped to [0, 1]) and the vector from the point to that nearest point."""
        a, e = self._a[edge], self._e[edge]
        w = points - a
        u = np.clip(np.einsum("ij,ij->i", w, e) / self._elen2[edge], 0.0, 1.0)
        to_nearest = u[:, None] * e - w
        return np.einsum("ij,ij->i", to_nearest, to_nearest), u, to_nearest

    def _inside_pairs(self, points: FloatArray) -> tuple[IntArray, IntArray, IntArray, IntArray]:
        """Pair-edge rows of the (point, obstacle) pairs with the point strictly inside the
        obstacle: (row point, row pair, row edge, pair point); pairs sorted by point."""
        item, obstacle = self._box_pairs(points, points, 0.0)
        empty = np.zeros(0, dtype=np.intp)
        if item.size == 0:
            return empty, empty, empty, empty
        pair, edge = self._expand(obstacle)
        row_point = item[pair]
        odd = self._parity(points[row_point], pair, edge)
        if not odd.any():
            return empty, empty, empty, empty
        keep = odd[pair]
        pair, edge, row_point = pair[keep], edge[keep], row_point[keep]
        # Strictly inside: farther than _BOUNDARY_EPS from every edge of that polygon.
        d2, _, _ = self._segment_nearest(points[row_point], edge)
        starts = _group_starts(pair)
        strict = np.minimum.reduceat(d2, starts) > _BOUNDARY_EPS * _BOUNDARY_EPS
        keep = np.repeat(strict, np.diff(np.append(starts, len(pair))))
        return row_point[keep], pair[keep], edge[keep], item[np.unique(pair[keep])]

    # ---- queries ---------------------------------------------------------------------------
    def contains(self, points: ArrayLike) -> BoolArray:
        """(N,) bool: is each (N, 2) point strictly inside any obstacle (boundary excluded)?"""
        pts = np.asarray(points, dtype=np.float64)
        inside = np.zeros(len(pts), dtype=bool)
        if not self._obstacles or len(pts) == 0:
            return inside
        _, _, _, pair_point = self._inside_pairs(pts)
        inside[pair_point] = True
        return inside

    def lidar(self, origins: ArrayLike, directions: ArrayLike, max_range: float) -> FloatArray:
        """Range along each ray to the first obstacle edge (paper §2: limited sensing range).

        Args:
            origins: (N, 2) ray origins (robot positions).
            directions: (N, L, 2) unit ray directions, or (L, 2) shared by all robots.
            max_range: the sensing range (SB); rays that hit nothing closer return it.

        Returns:
            (N, L) float64 distances in [0, max_range]. Edges are one-sided: they are seen
            from the obstacle's outside only (that is what lets half of them be culled), so
            a robot strictly inside an obstacle does not see that obstacle's walls. The
            world pushes such robots out (``push_out``) before sensing.
        """
        orig = np.asarray(origins, dtype=np.float64)
        dirs = np.asarray(directions, dtype=np.float64)
        max_range = float(max_range)
        if not max_range >= 0.0:
            raise ValueError(f"lidar max_range must be >= 0, got {max_range!r}")
        n_rays = dirs.shape[-2]
        if not self._obstacles or len(orig) == 0 or n_rays == 0:
            return np.full((len(orig), n_rays), max_range)
        # Cull 1: obstacle boxes grown by the range, (P, N).
        near = self._box_mask(orig, orig, max_range)
        if not near.any():
            return np.full((len(orig), n_rays), max_range)
        robot, edge = self._edge_pairs(near)
        ex, ey = self._ex[edge], self._ey[edge]
        # w: from the origin to the edge's start.
        wx = self._a[:, 0][edge] - orig[:, 0][robot]
        wy = self._a[:, 1][edge] - orig[:, 1][robot]
        # Ray o + t d meets edge a + u e at t = (w x e)/(d x e), u = (w x d)/(d x e).
        # (w x e) <= 0 says the origin is on the outer side of the edge's line; (d x e) < 0
        # says the ray goes in. From outside, the first edge a ray meets is one it enters
        # through, so back-facing edges are culled (about half of them) and t >= 0 follows
        # from (d x e) < 0.
        w_cross_e = wx * ey - wy * ex
        # Cull 2: edges farther than the range cannot be hit (nearest point a + s e).
        # -(w . e) / |e|^2, as (w . e) / -|e|^2 (the same bits) to save a negation.
        s = wx * ex
        s += wy * ey
        s /= self._neg_elen2[edge]
        np.clip(s, 0.0, 1.0, out=s)
        near_x = wx + s * ex
        near_y = wy + s * ey
        keep = (w_cross_e <= self._outside_tol[edge]) & (
            near_x * near_x + near_y * near_y < max_range * max_range
        )
        kept = np.flatnonzero(keep)
        if kept.size == 0:
            return np.full((len(orig), n_rays), max_range)
        robot, wx, wy, ex, ey = robot[kept], wx[kept], wy[kept], ex[kept], ey[kept]
        if dirs.ndim == 3:
            dx, dy = dirs[..., 0][robot], dirs[..., 1][robot]  # (Q, L)
            denom = dx * ey[:, None]
            denom -= dy * ex[:, None]
        else:
            dx, dy = dirs[None, :, 0], dirs[None, :, 1]  # (1, L), broadcast
            denom = self._ray_denominators(dirs)[edge[kept]]
        wx, wy = wx[:, None], wy[:, None]
        w_cross_d = wx * dy
        w_cross_d -= wy * dx
        with np.errstate(divide="ignore", invalid="ignore"):
            u = w_cross_d / denom
            # min(., 0): an origin within _BOUNDARY_EPS inside the line reads 0, not -1e-11.
            t = np.minimum(w_cross_e[kept], 0.0)[:, None] / denom
        # NaN/inf from rays parallel to an edge fail these comparisons and are discarded.
        hit = denom < 0.0
        hit &= u >= -_EDGE_PARAM_SLACK
        hit &= u <= 1.0 + _EDGE_PARAM_SLACK
        t = np.where(hit, t, np.inf)
        # max_range > 0 here (with 0 no edge passes cull 2), as _min_per_robot requires.
        return _min_per_robot(t, robot, len(orig), max_range)

    def cut_motion(
        self, start: ArrayLike, end: ArrayLike, margin: float
    ) -> tuple[FloatArray, BoolArray]:
        """Stop moves that would enter an obstacle (a robot never enters one).

        Each robot moves on the segment start -> end. If the segment enters an obstacle
        (crosses an edge from outside to inside), the robot stops `margin` before the first
        such crossing along its path, never behind its start:
        ``t = max(0, t_hit - margin / |move|)``. Crossings from inside to outside are not
        obstacles: a robot that a moving obstacle ran over may leave it.

        Args:
            start: (N, 2) positions before the move.
            end: (N, 2) intended positions.
            margin: distance to keep before the crossing, >= 0.

        Returns:
            (new_end (N, 2), hit (N,) bool marking the robots whose move was cut).
        """
        if not margin >= 0.0:
            raise ValueError(f"cut_motion margin must be >= 0, got {margin!r}")
        p0 = np.asarray(start, dtype=np.float64)
        new_end = np.array(end, dtype=np.float64)
        hit = np.zeros(len(p0), dtype=bool)
        if not self._obstacles or len(p0) == 0:
            return new_end, hit
        lo, hi = np.minimum(p0, new_end), np.maximum(p0, new_end)
        # Cull 1: move boxes against obstacle boxes (moves are ~0.1 long, so few pairs).
        # Few pairs (the moves are short), so the sparse expansion is the cheaper one here.
        item, obstacle = self._box_pairs(lo, hi, _BOUNDARY_EPS)
        if item.size == 0:
            return new_end, hit
        pair, edge = self._expand(obstacle)
        robot = item[pair]
        # Cull 2: move boxes against edge boxes.
        edge_lo, edge_hi = self._edge_boxes()
        overlap = (lo[robot] <= edge_hi[edge]) & (hi[robot] >= edge_lo[edge])
        overlap = overlap[:, 0] & overlap[:, 1]
        robot, edge = robot[overlap], edge[overlap]
        if robot.size == 0:
            return new_end, hit
        move = new_end - p0
        a = self._a[edge]
        m = move[robot]
        e = self._e[edge]
        w = a - p0[robot]
        # (m x e) < 0 <=> the move goes against the outward normal, i.e. enters (CCW rings).
        denom = m[:, 0] * e[:, 1] - m[:, 1] * e[:, 0]
        length = np.sqrt(np.einsum("ij,ij->i", m, m))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
            u = (w[:, 0] * m[:, 1] - w[:, 1] * m[:, 0]) / denom
            t_slack = _BOUNDARY_EPS / length
        entering = (
            (denom < 0.0)
            & (t >= -t_slack)
            & (t <= 1.0 + t_slack)
            & (u >= -_EDGE_PARAM_SLACK)
            & (u <= 1.0 + _EDGE_PARAM_SLACK)
        )
        if not entering.any():
            return new_end, hit
        robot, t, length = robot[entering], t[entering], length[entering]
        starts = _group_starts(robot)
        first = np.minimum.reduceat(t, starts)
        movers = robot[starts]
        t_stop = np.maximum(0.0, first - margin / length[starts])
        new_end[movers] = p0[movers] + t_stop[:, None] * move[movers]
        hit[movers] = True
        return new_end, hit

    def push_out(self, points: ArrayLike, margin: float) -> tuple[FloatArray, BoolArray]:
        """Move points that are strictly inside an obstacle (e.g. run over by a moving one)
        to the nearest boundary point plus `margin` outward.

        For a point inside, every edge of the obstacles near it proposes a spot: the edge's
        nearest point plus `margin` along the edge's outward normal; when that nearest point
        is a vertex, `margin` along the direction from the point to the vertex, or, at a
        reflex vertex, the miter point `margin` clear of both edges along the notch's
        bisector (the straight continuation can re-enter a notch narrower than 90°). The
        nearest proposal that is not inside any obstacle wins; for a lone obstacle that is
        the nearest boundary point plus `margin` outward. Proposals that land in another obstacle
        are skipped, so a point in an overlap or beside a gap narrower than `margin` is not
        bounced between two obstacles. If every proposal is inside something, the point
        goes to the nearest one and the search repeats (up to ``_PUSH_ITERATIONS`` rounds).

        Args:
            points: (N, 2) positions.
            margin: distance to keep outside the boundary, >= 0.

        Returns:
            (new points (N, 2), pushed (N,) bool marking the points that were moved).
        """
        if not margin >= 0.0:
            raise ValueError(f"push_out margin must be >= 0, got {margin!r}")
        pts = np.array(points, dtype=np.float64)
        pushed = np.zeros(len(pts), dtype=bool)
        if not self._obstacles or len(pts) == 0:
            return pts, pushed
        margin = float(margin)
        for _ in range(_PUSH_ITERATIONS):
            row_point, _, edge, _ = self._inside_pairs(pts)
            if row_point.size == 0:
                break
            # Depth of each inside point = distance to the nearest boundary of an obstacle
            # holding it; rows are sorted by point.
            d2, _, _ = self._segment_nearest(pts[row_point], edge)
            starts = _group_starts(row_point)
            inside = row_point[starts]
            depth = np.sqrt(np.minimum.reduceat(d2, starts))
            # Obstacles whose box lies within depth + 2 margin may hold the best exit.
            sub = pts[inside]
            reach = (depth + 2.0 * margin + _BOUNDARY_EPS)[:, None]
            item, obstacle = self._box_pairs(sub - reach, sub + reach, 0.0)
            pair, edge = self._expand(obstacle)
            row = item[pair]
            d2, u, to_nearest = self._segment_nearest(sub[row], edge)
            offset = self._normal[edge]
            at_vertex = ((u <= 0.0) | (u >= 1.0)) & (d2 > _BOUNDARY_EPS * _BOUNDARY_EPS)
            offset[at_vertex] = to_nearest[at_vertex] / np.sqrt(d2[at_vertex])[:, None]
            # At a reflex vertex the straight continuation of point -> vertex can go back
            # into the polygon (when the notch is narrower than 90°); the miter offset leaves
            # along the notch's bisector, `margin` clear of both edges.
            vertex = np.where(u >= 1.0, self._next_edge[edge], edge)
            at_reflex = at_vertex & self._reflex[vertex]
            offset[at_reflex] = self._miter[vertex[at_reflex]]
            proposal = sub[row] + to_nearest + margin * offset
            step = proposal - sub[row]
            cost = np.einsum("ij,ij->i", step, step)
            valid = ~self.contains(proposal)
            # Nearest valid proposal per point; if none is valid, the nearest boundary (the
            # smallest d2) and another round.
            fallback = np.where(valid, 0.0, 1.0)
            order = np.lexsort((np.where(valid, cost, d2), fallback, row))
            best = order[_group_starts(row[order])]
            pts[inside] = proposal[best]
            pushed[inside] = True
            if valid[best].all():
                break
        return pts, pushed
