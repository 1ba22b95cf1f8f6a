"""The rule controller of Lee & Chong (2008) as a policy acting from the observation alone.

Every robot runs the same memoryless rule on its own observation (``swarm_env.params.
ObservationLayout``): goal direction G, the K nearest robots within SB as relative positions
with a mask, and L lidar ranges, all in the robot's own frame with the robot at the origin.
Nothing else is read: no world state, no robot identities, no memory between steps. So the
controller is as decentralised as the paper's robots, and it is compared with learned
policies on equal terms.

The paper's flowchart (Fig. 2) picks one of three behaviours per robot and cycle:

- **partition** (§4.2) when an obstacle is seen within SB in the forward field: passageways
  between obstacle hits (or an obstacle and the SB edge) are found in the lidar ring, the
  favourite one maximises |f_j| = w_j/d_j (eq. 8), and its area A(|f|max) replaces A(G);
- **unification** (§4.3) when no obstacle is seen but robots of another swarm are: the
  unification area A(U) and the end points p_rn, p_ln of r_i's own lattice arc;
- **maintenance** (§4.1) otherwise: s1 = the nearest robot in A(G), else the virtual point
  p_v at d_v along G; s2 minimises |p_s1 − p_s2| + |p_s2 − p_i|.

Each computes the target p_ti with ALGORITHM-1 (``phi_interaction``). Read literally the
rules do not move the swarm toward the goal (the front robots' triangles with p_v settle
within a few hundredths of d_u), so by default every robot also advances by
``drift``·max_step along its area direction, G or f_max: the paper's "maintenance while
navigating toward a goal" (§2) and "|f|max forces r_i to move in a certain direction"
(§4.2). The action is the displacement to the target as a fraction of ``max_step``,
capped at norm 1. A fourth code, **isolated**, marks robots that see no robot at all.

Points the paper leaves open are parameters of ``LeeChongPolicy`` (see ``ControllerChoices``);
``docs/controller.md`` gives the reason for each default and what was measured.

Everything is vectorised over a leading robot axis; the only loop is the growth of the
K-node link graph in ``detects_other_swarm``, which stops as soon as it stops changing.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_env.params import FlockingParams, ObservationLayout

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]
ComplexArray = NDArray[np.complex128]

BEHAVIORS: tuple[str, ...] = ("maintenance", "partition", "unification", "isolated")
"""Names of the behaviour codes in ``LeeChongPolicy.last_behavior`` (index = code)."""
MAINTENANCE, PARTITION, UNIFICATION, ISOLATED = 0, 1, 2, 3

VIRTUAL = -1
"""Slot index standing for the virtual point p_v in ``Triangle.s1``/``s2``."""
NO_ROBOT = -2
"""Slot index meaning "no point at all" (an isolated robot has no s2)."""

NAVIGATION_READINGS = ("literal", "leader_drift", "drift")
ISOLATED_MODES = ("goal", "stay")

# Lengths below this (times d_u) are zero: coincident points have no direction.
_EPS = 1e-9
# Costs within this (times d_u) of the best are ties, broken by a fixed order on directions
# (``_tie_key``), so the choice never depends on the order of the neighbour slots.
# float32 observations of a rotated world differ by ~1e-7 d_u, well inside this.
_TIE = 1e-5
_SQRT3 = math.sqrt(3.0)
# Where the tie-breaking order on directions wraps (radians from the reference direction).
_TIE_CUT = 2.5
# Angles within this (radians) are equal: float32 observations carry ~1e-7 of noise.
_ANGLE_TIE = 1e-6


# ---- small vector helpers -------------------------------------------------------------------
# Points are handled internally as complex numbers x + iy: a rotation is one multiply, and
# each of |z|, arg z is one ufunc call (this keeps ``act`` well under a millisecond).
def _complex(points: ArrayLike) -> ComplexArray:
    """(..., 2) real points -> (...) complex."""
    a = np.ascontiguousarray(points, dtype=np.float64)
    if a.shape[-1:] != (2,):
        raise ValueError(f"points must have a last axis of size 2, got shape {a.shape}")
    return a.view(np.complex128)[..., 0]


def _real(z: ComplexArray) -> FloatArray:
    """(...) complex -> (..., 2) real points; a view of ``z`` when it is contiguous
    complex128 (callers pass fresh temporaries), else of a converted copy."""
    # A complex array already is its (x, y) pairs in memory: viewing it is exact and cheaper
    # than stacking .real and .imag.
    shape = np.shape(z)  # ascontiguousarray makes a 0-d input 1-d
    return np.ascontiguousarray(z, dtype=np.complex128).view(np.float64).reshape((*shape, 2))


def _cunit(z: ComplexArray, fallback: ComplexArray | complex, eps: float) -> ComplexArray:
    """z / |z|, or ``fallback`` where |z| <= eps (a zero vector has no direction)."""
    r = np.abs(z)
    ok = r > eps
    if ok.all():  # the usual case: the same quotient, without the two selections
        return z / r
    return np.where(ok, z / np.where(ok, r, 1.0), fallback)


def _norm(v: FloatArray) -> FloatArray:
    """Euclidean norm over the last axis of real (..., 2) vectors."""
    return np.hypot(v[..., 0], v[..., 1])


def _tie_key(angle: FloatArray) -> FloatArray:
    """A fixed order on directions (signed angles from the reference direction), used only
    to break exact ties. Its one discontinuity is at a generic angle (``_TIE_CUT``), not at
    0 or ±π where mirror-symmetric or lattice configurations put candidates, so float
    rounding never flips it; mirror pairs ±a (a < 143°) go to the clockwise one, -a."""
    a = angle - _TIE_CUT
    # = np.mod(a, 2π) bit for bit (see _mod_2pi): here -2π < a < 2π and a is never -0
    return a + np.where(a < 0, 2 * math.pi, 0.0)


def _mod_2pi(a: FloatArray) -> FloatArray:
    """``np.mod(a, 2π)`` bit for bit, for |a| <= 2π (e.g. a difference of two angles).

    There fmod(a, 2π) is a itself, so numpy's remainder only adds 2π to a negative a and
    turns a zero result (a = -0, or a = 2π) into +0; written out, that is a few cheap
    elementwise operations instead of a divmod per element (np.mod is ~4× slower).
    """
    two_pi = 2 * math.pi
    out = a + np.where(a < 0, two_pi, 0.0)  # a + 0.0 also turns -0 into +0, as np.mod does
    out[a == two_pi] = 0.0
    return out


def _pick(
    cost: FloatArray, eligible: BoolArray, key: FloatArray, tol: float
) -> tuple[IntArray, BoolArray]:
    """Per row, the eligible slot of least cost; near-ties (within ``tol``) are broken by
    ``key``, the ``_tie_key`` of the slots' angles (computed once per frame, ``_Frame.key``).

    Returns (slot index (N,), found (N,)). Rows with no eligible slot get found False (and
    the slot of least key). Breaking ties by a geometric key (not by slot order) keeps the
    policy invariant under permutations of the slots and equivariant under rotations.
    """
    c = np.where(eligible, cost, np.inf)
    # The least cost, read at its argmin: the same number as c.min(axis=1), but a row-wise
    # argmin over a short axis is about twice as fast as the min reduction. (Here and below,
    # the ndarray methods skip the ~1 µs Python wrapper of np.argmin & co.)
    best = c[np.arange(len(c)), c.argmin(axis=1)]
    near = c <= (best + tol)[:, None]
    return np.where(near, key, np.inf).argmin(axis=1), np.isfinite(best)


# ---- ALGORITHM-1 ----------------------------------------------------------------------------
def _phi(
    s1: ComplexArray, s2: ComplexArray, pi: ComplexArray | complex, d_u: float, fallback: Any
) -> ComplexArray:
    """``phi_interaction`` on complex points."""
    eps = _EPS * d_u
    e = s2 - s1
    n = 1j * e  # the paper's φ + π/2: the line direction p_s1→p_s2 turned counter-clockwise
    mid = 0.5 * (s1 + s2)
    away = pi - mid
    n = np.where((away * np.conj(n)).real < 0, -n, n)  # toward p_i (kept on the line)
    length = np.abs(e)
    ok = length > eps
    if ok.all():  # the usual case: no coincident neighbours, so no fallback direction needed
        n_hat = n / length
    else:
        n_hat = np.where(ok, n / np.where(ok, length, 1.0), _cunit(away, fallback, eps))
    return (pi + s1 + s2) / 3.0 + (d_u / _SQRT3) * n_hat


def phi_interaction(
    p_s1: ArrayLike,
    p_s2: ArrayLike,
    p_i: ArrayLike | None = None,
    *,
    d_u: float = 1.0,
    fallback: ArrayLike | None = None,
) -> FloatArray:
    """ALGORITHM-1 (paper §3): the target p_ti of a robot at p_i with neighbours p_s1, p_s2.

    p_ti = centroid(p_i, p_s1, p_s2) + (d_u/√3)·n̂, n̂ the unit normal to the line p_s1p_s2.
    The paper's lines 3–4 take n̂ at angle φ + π/2, φ the angle of the line, which leaves the
    side of the line open (a line has two normals, and φ of an undirected line depends on the
    robot's axes). We take the normal **on p_i's side** of the line: it is the only choice
    that does not depend on the frame and makes the equilateral configuration a fixed point
    (centroid + circumradius d_u/√3 = apex). For fixed neighbours the fixed point is the
    apex at height (√3/2)·d_u over the midpoint of p_s1p_s2: an isosceles triangle (§3).

    Degenerate input stays finite: when p_i lies on the line we take the paper's literal
    normal (the direction p_s1→p_s2 turned by +π/2); when p_s1 = p_s2 the normal is the
    direction from them to p_i, and when all three coincide it is ``fallback`` (default the
    frame's x axis; the policy passes its area direction, G or f_max).

    Args:
        p_s1, p_s2: (..., 2) neighbour positions.
        p_i: (..., 2) the robot's position; default the origin (the robot's own frame).
        d_u: the uniform distance.
        fallback: (..., 2) unit direction used when all three points coincide.

    Returns:
        (..., 2) float64 target positions, in the same frame as the inputs.
    """
    s1 = np.asarray(p_s1, dtype=np.float64)
    s2 = np.asarray(p_s2, dtype=np.float64)
    pi = np.zeros_like(s1) if p_i is None else np.asarray(p_i, dtype=np.float64)
    fb = np.array([1.0, 0.0]) if fallback is None else np.asarray(fallback, dtype=np.float64)
    s1, s2, pi, fb = np.broadcast_arrays(s1, s2, pi, fb)
    out = _phi(_complex(s1), _complex(s2), _complex(pi), d_u, _complex(fb))
    return _real(out)


# ---- neighbour selection (maintenance §4.1 and partition §4.2) -----------------------------
class Triangle(NamedTuple):
    """The triangle T_i = {p_i, p_s1, p_s2} a robot chose, and its target (robot frame).

    Attributes:
        p_s1, p_s2: (N, 2) positions of the two neighbours (p_v where virtual).
        s1, s2: (N,) slot indices; ``VIRTUAL`` for the virtual point p_v, ``NO_ROBOT`` when
            there is no such point (s2 of a robot that sees nobody).
        target: (N, 2) p_ti from ``phi_interaction`` (p_v itself for a robot seeing nobody).
    """

    p_s1: FloatArray
    p_s2: FloatArray
    s1: IntArray
    s2: IntArray
    target: FloatArray


def _as_neighbors(neighbors: ArrayLike, mask: ArrayLike) -> tuple[ComplexArray, BoolArray]:
    """Neighbours as (N, K) complex and the mask as (N, K) bool, from (N, K, 2) or (N, 2K)."""
    rel = np.asarray(neighbors, dtype=np.float64)
    if rel.ndim == 2:  # flat (N, 2K) as in the observation
        rel = rel.reshape(len(rel), -1, 2)
    m = np.asarray(mask) > 0.5
    if rel.ndim != 3 or rel.shape[:2] != m.shape or rel.shape[-1] != 2:
        raise ValueError(f"neighbors {rel.shape} and mask {m.shape} do not match (N, K, 2)/(N, K)")
    return _complex(rel), m


def _as_directions(direction: ArrayLike, n: int) -> ComplexArray:
    """(N, 2) or (2,) directions -> (N,) complex unit numbers (x axis where zero)."""
    d = np.asarray(direction, dtype=np.float64)
    if d.shape != (n, 2):  # broadcast_to costs more than the rest of this function
        d = np.broadcast_to(d, (n, 2))
    return _unit_directions(_complex(d))


def _unit_directions(z: ComplexArray) -> ComplexArray:
    """Complex directions scaled to length 1; the x axis where (nearly) zero."""
    return _cunit(z, 1.0 + 0j, 1e-12)


class _Frame(NamedTuple):
    """Neighbours seen in the frame whose x axis is a reference direction (G or f_max)."""

    w: ComplexArray  # (N, K) positions in that frame
    r: FloatArray  # (N, K) distances
    angle: FloatArray  # (N, K) signed angle from the direction, (-π, π], ccw > 0
    valid: BoolArray  # (N, K) visible and not coincident with p_i (no direction)
    key: FloatArray  # (N, K) ``_tie_key(angle)``, shared by every ``_pick`` in this frame

    def take(self, rows: IntArray) -> _Frame:
        """The same frame for a subset of the robots."""
        return _Frame(
            self.w[rows], self.r[rows], self.angle[rows], self.valid[rows], self.key[rows]
        )


def _frame(z: ComplexArray, mask: BoolArray, direction: ComplexArray, eps: float) -> _Frame:
    w = z * np.conj(direction)[:, None]
    r = np.abs(w)
    angle = np.arctan2(w.imag, w.real)  # np.angle(w), without its Python-level overhead
    return _Frame(w, r, angle, mask & (r > eps), _tie_key(angle))


def _sector_rule(
    f: _Frame, half_angle: float | FloatArray, d_u: float, d_v: float
) -> tuple[ComplexArray, ComplexArray, IntArray, IntArray, ComplexArray]:
    """``sector_rule`` in the direction's frame: (p_s1, p_s2, s1, s2, target).

    ``half_angle`` is a scalar or one value per robot (N,).
    """
    n, k = f.r.shape
    rows = np.arange(n)
    tie = _TIE * d_u
    limit = np.asarray(half_angle, dtype=np.float64) + 1e-9
    area = f.valid & (np.abs(f.angle) <= (limit[:, None] if limit.ndim else limit))
    i1, found1 = _pick(f.r, area, f.key, tie)
    s1w = np.where(found1, f.w[rows, i1], d_v)  # else p_v, at d_v along the direction
    cost = np.abs(f.w - s1w[:, None]) + f.r
    eligible = f.valid & (np.arange(k) != np.where(found1, i1, k)[:, None])  # s1 excluded
    i2, found2 = _pick(cost, eligible, f.key, tie)
    s2w = np.where(found2, f.w[rows, i2], d_v)  # a lone s1 completes its triangle with p_v
    target = _phi(s1w, s2w, 0.0, d_u, 1.0 + 0j)
    nobody = ~(found1 | found2)
    target = np.where(nobody, d_v, target)
    s1 = np.where(found1, i1, VIRTUAL)
    s2 = np.where(found2, i2, np.where(found1, VIRTUAL, NO_ROBOT))
    return s1w, s2w, s1.astype(np.intp), s2.astype(np.intp), target


def sector_rule(
    neighbors: ArrayLike,
    mask: ArrayLike,
    direction: ArrayLike,
    *,
    half_angle: float,
    d_u: float = 1.0,
    d_v: float = 1.2,
) -> Triangle:
    """The neighbour choice shared by maintenance (§4.1) and partition (§4.2).

    s1 = the nearest robot in A(direction) (a sector of ``half_angle`` around ``direction``
    within SB), else the virtual point p_v at ``d_v`` along ``direction``; s2 = the robot
    minimising |p_s1 − p_s2| + |p_s2 − p_i| (s1 excluded). A robot seeing one robot only,
    which is s1, completes its triangle with p_v (the paper's own stand-in for a missing
    neighbour). A robot seeing no robot gets p_v as its target. A robot coincident with p_i
    has no direction and is never chosen. Near-ties (within 1e-5·d_u) go to the smallest
    signed angle from ``direction``, never to a slot's position in the array.

    Args:
        neighbors: (N, K, 2) or (N, 2K) relative positions (robot frame); mask: (N, K).
        direction: (N, 2) or (2,) the direction of the area (G, or f_max for partition).
        half_angle: half-angle of A(direction), radians.
        d_u: the uniform distance; d_v: the distance of p_v.

    Returns:
        A ``Triangle`` (robot frame).
    """
    z, m = _as_neighbors(neighbors, mask)
    d = _as_directions(direction, len(z))
    s1w, s2w, s1, s2, target = _sector_rule(_frame(z, m, d, _EPS * d_u), half_angle, d_u, d_v)
    return Triangle(_real(s1w * d), _real(s2w * d), s1, s2, _real(target * d))


def maintenance(
    neighbors: ArrayLike,
    mask: ArrayLike,
    goal: ArrayLike,
    *,
    half_angle: float,
    d_u: float = 1.0,
    d_v: float = 1.2,
) -> Triangle:
    """Team maintenance (paper §4.1): ``sector_rule`` with the goal area A(G).

    s1 = the nearest robot in A(G), else p_v at d_v along G; s2 minimises the path
    p_s1 → p_s2 → p_i; p_ti = ``phi_interaction``. See ``sector_rule`` for the arguments.
    """
    return sector_rule(neighbors, mask, goal, half_angle=half_angle, d_u=d_u, d_v=d_v)


# ---- partition (§4.2) -----------------------------------------------------------------------
@dataclass
class Passageways:
    """Passageways seen in each robot's lidar ring, and the favourite one (paper §4.2).

    Per robot (N,): ``obstacle_ahead`` (an obstacle within SB in the forward field),
    ``found`` (a passageway exists), ``direction`` (unit direction of f_max; G where no
    obstacle is ahead; the most open forward ray where none is found), ``magnitude``
    (|f|max = w/d, 0 where none), ``width`` and ``distance`` (w and d of the favourite).
    Per passageway (M,): ``gap_robot`` (whose), ``gap_width``, ``gap_distance``,
    ``gap_center`` (M, 2) and ``gap_magnitude``.
    """

    obstacle_ahead: BoolArray
    found: BoolArray
    direction: FloatArray
    magnitude: FloatArray
    width: FloatArray
    distance: FloatArray
    gap_robot: IntArray
    gap_width: FloatArray
    gap_distance: FloatArray
    gap_center: FloatArray
    gap_magnitude: FloatArray


@functools.lru_cache(maxsize=8)
def _ray_tables(n_rays: int) -> tuple[ComplexArray, ComplexArray]:
    """Unit directions of the L lidar rays (robot frame), and of a ring rolled so that ray
    L/2 points along +x (the goal frame)."""
    step = 2 * math.pi / n_rays
    ray = np.exp(1j * step * np.arange(n_rays))
    base = np.exp(1j * step * (np.arange(n_rays) - n_rays // 2))
    ray.setflags(write=False)
    base.setflags(write=False)
    return ray, base


@functools.lru_cache(maxsize=8)
def _roll_table(n_rays: int) -> IntArray:
    """Row s: the ray indices of a ring rolled by s, (s + j) mod L (one lookup per robot
    replaces an (N, L) integer modulo)."""
    j = np.arange(n_rays)
    table = (j[:, None] + j[None, :]) % n_rays
    table.setflags(write=False)
    return table


def _gaps_in_field(
    ranges: FloatArray, dirs: ComplexArray, field: BoolArray, free: BoolArray, sb: float
) -> tuple[IntArray, IntArray, FloatArray, ComplexArray]:
    """The runs of free rays inside ``field`` (rays of a ring already rolled so the field is
    contiguous; ``dirs`` their unit directions as complex numbers), with their bounding
    points. Returns (robot, rank of the run in its row, width, centre) per run."""
    n_rays = ranges.shape[1]
    open_ = field & free
    starts = open_.copy()
    starts[:, 1:] &= ~open_[:, :-1]
    ends = open_.copy()
    ends[:, :-1] &= ~open_[:, 1:]
    robot, j0 = starts.nonzero()  # row-major: runs come in the same order in both
    j1 = ends.nonzero()[1]
    # A run's rank in its row: its place in the list minus that of its row's first run.
    rank = np.arange(len(robot)) - robot.searchsorted(robot)
    # Both sides of every run at once, with flat indices into the rows (1-D gathers are the
    # cheapest): the run is closed by the obstacle on the next ray out if there is one (a
    # hit point); else by the SB edge on its outermost free ray ("an obstacle and the SB
    # edge"). The right (clockwise) side comes first, then the left side.
    base = np.concatenate([robot, robot]) * n_rays
    edge = base + np.concatenate([j0, j1])
    out = base + np.concatenate([j0 - 1, j1 + 1]) % n_rays
    hit = ~free.ravel()[out]
    dirs_flat = dirs.ravel()
    p_hit = ranges.ravel()[out] * dirs_flat[out]
    right, left = np.split(np.where(hit, p_hit, sb * dirs_flat[edge]), 2)
    return robot, rank, np.abs(left - right), 0.5 * (left + right)


def find_passageways(
    lidar: ArrayLike,
    goal: ArrayLike,
    *,
    sensing_radius: float,
    forward_half_angle: float = math.pi / 2,
    free_fraction: float = 1.0,
) -> Passageways:
    """Passageways from the lidar ring (paper §4.2, Fig. 5), vectorised over robots.

    Ray k points at angle 2πk/L (robot frame). A ray is *free* when its range is at least
    ``free_fraction``·SB (1: no obstacle within SB) and *blocked* when an obstacle is within
    SB. A passageway s_j is a maximal run of free rays in the forward field (rays within
    ``forward_half_angle`` of G), bounded on each side by the hit point of the next ray out
    when that ray is not free, else by the SB point of the run's outermost ray: a gap
    between two obstacles, or between an obstacle and the SB edge. Its width w_j is the
    distance between the two bounding points (shortened by SB, as the paper notes), d_j the
    distance from p_i to their midpoint, and |f_j| = w_j/d_j (eq. 8), pointing at the
    midpoint. The favourite has the largest |f_j| (near-ties, within 1e-5 relative, by a fixed
    angular order that prefers the clockwise one of a mirror pair).

    If the forward field holds no passageway, the whole ring is searched (a robot facing a
    wall turns to the side); if there is none at all, ``direction`` is the most open forward
    ray and ``found`` is False.

    Args:
        lidar: (N, L) ranges; goal: (N, 2) or (2,) goal direction (robot frame).
        sensing_radius: SB; ranges >= SB mean "no obstacle".
        forward_half_angle: half-angle of the forward field, radians.
        free_fraction: a ray with range >= free_fraction·SB is free, in (0, 1].

    Returns:
        A ``Passageways`` (robot frame).
    """
    r = np.asarray(lidar, dtype=np.float64)
    if r.ndim != 2:
        raise ValueError(f"lidar must have shape (N, L), got {r.shape}")
    n = len(r)
    gc = _as_directions(goal, n)
    raw = _passageways(r, gc, float(sensing_radius), forward_half_angle, free_fraction)
    mag, w, d = np.zeros(n), np.zeros(n), np.zeros(n)
    rows, found, pick = raw.rows, raw.found, raw.pick
    if len(raw.robot):
        mag[rows] = np.where(found, raw.magnitude[pick], 0.0)
        w[rows] = np.where(found, raw.width[pick], 0.0)
        d[rows] = np.where(found, raw.distance[pick], 0.0)
    ok = np.zeros(n, dtype=bool)
    ok[rows] = found
    return Passageways(
        obstacle_ahead=raw.obstacle_ahead,
        found=ok,
        direction=_real(raw.direction),
        magnitude=mag,
        width=w,
        distance=d,
        gap_robot=rows[raw.robot],
        gap_width=raw.width,
        gap_distance=raw.distance,
        gap_center=_real(raw.center * gc[rows[raw.robot]]),
        gap_magnitude=raw.magnitude,
    )


class _PassagewaysRaw(NamedTuple):
    """``find_passageways``' result as computed: complex points, favourites by index."""

    obstacle_ahead: BoolArray  # (N,)
    direction: ComplexArray  # (N,) unit direction of f_max (G where no obstacle is ahead)
    rows: IntArray  # (M,) the robots with an obstacle ahead
    found: BoolArray  # (M,) whether each of them found a passageway
    pick: IntArray  # (M,) its favourite passageway (an index into the runs; 0 if none)
    robot: IntArray  # (R,) per passageway: whose (an index into ``rows``)
    width: FloatArray  # (R,)
    distance: FloatArray  # (R,)
    magnitude: FloatArray  # (R,)
    center: ComplexArray  # (R,) in the goal frame of its robot


def _passageways(
    r: FloatArray, gc: ComplexArray, sb: float, forward_half_angle: float, free_fraction: float
) -> _PassagewaysRaw:
    """``find_passageways`` on (N, L) ranges and (N,) complex unit goal directions."""
    n, n_rays = r.shape
    eps = 1e-6 * sb
    step = 2 * math.pi / n_rays
    ray, base = _ray_tables(n_rays)
    cos_fwd = math.cos(forward_half_angle) - 1e-9
    # Only robots with some obstacle within SB can have one ahead: the forward field is
    # computed for those alone (most robots, most of the time, see no obstacle at all).
    blocked = r < sb - eps
    obstacle_ahead = np.zeros(n, dtype=bool)
    seeing = np.nonzero(blocked.any(axis=1))[0]
    if len(seeing):
        forward_all = (ray[None, :] * np.conj(gc[seeing])[:, None]).real >= cos_fwd
        obstacle_ahead[seeing] = (forward_all & blocked[seeing]).any(axis=1)

    # Robots that see no obstacle ahead keep G; the rest is computed for the others only.
    direction = gc.copy()
    rows = obstacle_ahead.nonzero()[0]
    m = len(rows)
    robot, width, dist = np.zeros(0, dtype=np.intp), np.zeros(0), np.zeros(0)
    cz, magnitude = np.zeros(0, dtype=np.complex128), np.zeros(0)
    found, safe = np.zeros(0, dtype=bool), np.zeros(0, dtype=np.intp)
    if m:
        gr = gc[rows]
        # Roll each ring so the ray nearest G sits in the middle: the forward field is then
        # a contiguous block of indices and runs never wrap. Geometry is done in the goal
        # frame (G = +x): ray j of the rolled ring points at (j - L/2)·step - δ from G.
        g_angle = np.angle(gr)
        shift = np.rint(g_angle / step).astype(np.intp)
        order = _roll_table(n_rays)[(shift - n_rays // 2) % n_rays]
        ranges = r[rows[:, None], order].clip(0.0, sb)  # = take_along_axis(r[rows], order)
        dirs = base[None, :] * np.exp(-1j * (g_angle - shift * step))[:, None]  # (m, L)
        forward = dirs.real >= cos_fwd
        free = ranges >= free_fraction * sb - eps

        robot, rank, width, cz = _gaps_in_field(ranges, dirs, forward, free, sb)
        # Robots with no forward passageway search the whole ring.
        has_fwd = np.zeros(m, dtype=bool)
        has_fwd[robot] = True
        if not has_fwd.all():
            sub = np.flatnonzero(~has_fwd)
            ring = np.ones((len(sub), n_rays), dtype=bool)
            rb, rk, rw, rc = _gaps_in_field(ranges[sub], dirs[sub], ring, free[sub], sb)
            robot = np.concatenate([robot, sub[rb]])
            rank = np.concatenate([rank, rk])
            width = np.concatenate([width, rw])
            cz = np.concatenate([cz, rc])
        dist = np.abs(cz)
        magnitude = width / np.maximum(dist, eps)

        # Favourite per robot, on a dense (m, runs) table; near-ties (mirror-image gaps) go
        # by the fixed angular order of _tie_key, which float noise cannot flip.
        n_runs = n_rays // 2 + 1
        table = np.full((m, n_runs), -np.inf)
        table[robot, rank] = magnitude
        order_key = np.full((m, n_runs), np.inf)
        order_key[robot, rank] = _tie_key(np.angle(cz))
        best_mag = table.max(axis=1)
        found = np.isfinite(best_mag)
        near = table >= best_mag[:, None] * (1 - 1e-5)
        best = np.where(near, order_key, np.inf).argmin(axis=1)
        lookup = np.full((m, n_runs), -1, dtype=np.intp)
        lookup[robot, rank] = np.arange(len(robot))
        pick = lookup[np.arange(m), best]
        found &= pick >= 0
        safe = np.where(found, pick, 0)
        # Where nothing is found: the most open forward ray (ties: the one closest to G).
        open_key = np.where(forward, ranges + 1e-6 * dirs.real, -np.inf)
        fav = dirs[np.arange(m), open_key.argmax(axis=1)]
        if len(robot):
            fav = np.where(found, _cunit(cz[safe], fav, eps), fav)
        direction[rows] = fav * gr
    return _PassagewaysRaw(
        obstacle_ahead, direction, rows, found, safe, robot, width, dist, magnitude, cz
    )


def partition(
    neighbors: ArrayLike,
    mask: ArrayLike,
    goal: ArrayLike,
    lidar: ArrayLike,
    *,
    half_angle: float,
    sensing_radius: float,
    d_u: float = 1.0,
    d_v: float = 1.2,
    forward_half_angle: float = math.pi / 2,
    free_fraction: float = 1.0,
) -> tuple[Triangle, Passageways]:
    """Team partition (paper §4.2): A(|f|max) replaces A(G) in the maintenance rule.

    Robots that see no obstacle ahead keep A(G). p_v lies at d_v along f_max when no robot is
    in A(|f|max). See ``find_passageways`` and ``sector_rule`` for the arguments.
    """
    n = len(np.asarray(mask))
    g = _real(_as_directions(goal, n))
    pw = find_passageways(
        lidar,
        g,
        sensing_radius=sensing_radius,
        forward_half_angle=forward_half_angle,
        free_fraction=free_fraction,
    )
    tri = sector_rule(neighbors, mask, pw.direction, half_angle=half_angle, d_u=d_u, d_v=d_v)
    return tri, pw


# ---- unification (§4.3) ---------------------------------------------------------------------
def detects_other_swarm(
    neighbors: ArrayLike,
    mask: ArrayLike,
    *,
    link_distance: float,
    min_size: int = 1,
) -> tuple[BoolArray, BoolArray]:
    """How a robot recognises "another swarm" from its observation alone (paper §4.3).

    The robot and the robots it sees are nodes; two are linked when at most
    ``link_distance`` apart (the lattice link, (1+√3)/2·d_u by default: midway between d_u
    and the next lattice distance √3·d_u). Visible robots not connected to r_i through
    visible robots belong to another swarm; one is recognised when there are at least
    ``min_size`` of them.

    Returns:
        (detected (N,), other (N, K)): whether another swarm is seen, and which slots hold it.
    """
    z, m = _as_neighbors(neighbors, mask)
    return _other_swarm(z, m, link_distance, min_size)


@functools.lru_cache(maxsize=8)
def _node_pairs(n_nodes: int) -> tuple[IntArray, IntArray]:
    """The node pairs (i, j), i <= j, of the link graph."""
    i, j = np.triu_indices(n_nodes)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def _other_swarm(
    z: ComplexArray, m: BoolArray, link_distance: float, min_size: int
) -> tuple[BoolArray, BoolArray]:
    """``detects_other_swarm`` on complex neighbours ``z`` (N, K) and mask ``m`` (N, K)."""
    n, k = m.shape
    # Nodes along the first axis, robots along the last: every elementwise operation below
    # then runs over contiguous robots (on (N, K+1, K+1) blocks numpy's per-row overhead
    # costs more than the arithmetic). Hidden slots are NaN, so they link to nothing.
    # Single precision is plenty for a link test at ~1 d_u and halves the pairwise work.
    nodes = np.empty((k + 1, n), np.complex64)
    nodes[0] = 0.0  # r_i itself
    nodes[1:] = np.where(m, z, np.nan).T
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
        if grown.tobytes() == reach.tobytes():  # a cheap exact test on a few hundred bytes
            break
        reach = grown
    connected = np.unpackbits(reach[1:], axis=-1, count=n).T.view(bool)  # (N, K)
    other = m & ~connected
    return other.sum(axis=1) >= min_size, other


class Unification(NamedTuple):
    """Unification's result (paper §4.3, Fig. 6), robot frame.

    Attributes:
        triangle: the chosen T_i and target (meaningful where ``ok``).
        ok: (N,) whether the rule applies: D_u non-empty, its arc not closed all round, and
            a robot in A(U). Elsewhere the policy falls back to maintenance.
        p_ref, p_rn, p_ln: (N, 2) the reference point and the right/left arc ends.
        du_mask: (N, K) the members of D_u.
    """

    triangle: Triangle
    ok: BoolArray
    p_ref: FloatArray
    p_rn: FloatArray
    p_ln: FloatArray
    du_mask: BoolArray


class _UnificationRaw(NamedTuple):
    """``unification``'s result in the goal frame (complex points, slot indices)."""

    ok: BoolArray
    p_s1: ComplexArray
    p_s2: ComplexArray
    target: ComplexArray
    s1: IntArray
    s2: IntArray
    i_ref: IntArray
    i_rn: IntArray
    i_ln: IntArray
    du: BoolArray


def _unification(
    f: _Frame,
    half_angle: float,
    d_u: float,
    du_tolerance: float,
    step_tolerance: float,
    other: BoolArray | None,
) -> _UnificationRaw:
    """``unification`` in the goal frame ``f``."""
    n, k = f.r.shape
    rows = np.arange(n)
    # Row-major flat indices (row·K + slot): 1-D gathers are much cheaper than 2-D ones or
    # take_along_axis on these small arrays.
    krows = k * rows
    two_pi = 2 * math.pi
    reach = math.pi / 3 + step_tolerance
    du = f.valid & (np.abs(f.r - d_u) <= du_tolerance * d_u)
    abs_angle = np.abs(f.angle)
    # p_ref: least |angle| to G; mirror-image ties go by _tie_key (the clockwise one).
    i_ref, has_du = _pick(abs_angle, du, f.key, _ANGLE_TIE)
    a_ref = f.angle.ravel()[krows + i_ref]
    # The 60° walks, without a loop: sort D_u by angle counter-clockwise from p_ref; the
    # counter-clockwise walk stops at the first gap wider than 60° (+ tolerance) between
    # consecutive members, the clockwise walk (from p_ref downward through the wrap) at the
    # last. Stepping to the farthest member within reach, as the paper's walk does, never
    # crosses such a gap and never stops before one, so the end points are the same.
    offset = _mod_2pi(f.angle - a_ref[:, None])  # (N, K), ccw from p_ref
    member_off = np.where(du, offset, 2 * two_pi)
    order = member_off.argsort(axis=1)
    sorted_off = member_off.ravel()[order + krows[:, None]]
    count = du.sum(axis=1)
    # gap j: from member j to member j + 1, and from the last member on round to p_ref (2π).
    # Only the gaps of members (j < count) are read below, so row-wise writes suffice.
    gap = np.empty((n, k))
    np.subtract(sorted_off[:, 1:], sorted_off[:, :-1], out=gap[:, :-1])
    np.subtract(2 * two_pi, sorted_off[:, -1], out=gap[:, -1])
    last = krows + np.maximum(count - 1, 0)  # the last member (count = 0: a gap never read)
    gap.ravel()[last] = two_pi - sorted_off.ravel()[last]
    big = (gap > reach) & (np.arange(k) < count[:, None])
    ln = krows + big.argmax(axis=1)  # the first big gap: p_ln is the member before it
    closed = ~big.ravel()[ln]  # no big gap: the chain goes all round, r_i has no free side
    i_ln = order.ravel()[ln]
    ln_off = sorted_off.ravel()[ln]
    j_next = k - big[:, ::-1].argmax(axis=1)  # just after the last big gap
    wrap = j_next >= count  # the open side is just clockwise of p_ref: p_rn = p_ref
    rn = krows + np.minimum(j_next, k - 1)
    i_rn = np.where(wrap, i_ref, order.ravel()[rn])
    rn_off = np.where(wrap, two_pi, sorted_off.ravel()[rn])
    in_arc = (offset <= ln_off[:, None] + 1e-9) | (offset >= rn_off[:, None] - 1e-9)
    area = f.valid & (abs_angle <= half_angle + 1e-9) & ~in_arc & ~du
    if other is not None:
        area &= other
    i1, found1 = _pick(f.r, area, f.key, _TIE * d_u)
    ok = has_du & ~closed & found1
    w = f.w.ravel()
    p_s1, p_rn, p_ln = w[krows + i1], w[krows + i_rn], w[krows + i_ln]
    cost_rn = np.abs(p_s1 - p_rn) + np.abs(p_rn)
    cost_ln = np.abs(p_s1 - p_ln) + np.abs(p_ln)
    use_rn = cost_rn <= cost_ln + _TIE * d_u
    p_s2 = np.where(use_rn, p_rn, p_ln)
    s2 = np.where(use_rn, i_rn, i_ln)
    target = _phi(p_s1, p_s2, 0.0, d_u, 1.0 + 0j)
    return _UnificationRaw(ok, p_s1, p_s2, target, i1, s2, i_ref, i_rn, i_ln, du)


def unification(
    neighbors: ArrayLike,
    mask: ArrayLike,
    goal: ArrayLike,
    *,
    half_angle: float,
    d_u: float = 1.0,
    du_tolerance: float = 0.3,
    step_tolerance: float = math.radians(15.0),
    other: ArrayLike | None = None,
) -> Unification:
    """Team unification (paper §4.3, Fig. 6).

    D_u = the visible robots at about d_u (|dist − d_u| <= ``du_tolerance``·d_u). p_ref is
    the member of D_u closest in angle to G. From p_ref we step clockwise to the member
    that lies within the next 60° (+``step_tolerance``, radians) — the farthest such one —
    and repeat; the last reached is p_rn; counter-clockwise likewise gives p_ln. The arc
    from p_rn through p_ref to p_ln is r_i's own lattice side; A(U) is the part of A(G)
    (half-angle ``half_angle``, radians) outside it, holding no element of D_u.
    s1 = the nearest robot in A(U); s2 = p_rn or p_ln, whichever makes the path
    p_s1 → p_s2 → p_i shorter (ties: p_rn); p_ti = ``phi_interaction``.

    ``other`` (N, K), if given, restricts s1 to those slots: the policy passes the robots
    of the other swarm (``detects_other_swarm``). The paper's A(U) means the other swarm's
    side, but by angle alone a robot of r_i's own swarm just off the arc (e.g. a second
    lattice shell robot behind p_rn, once the lattice is slightly bent) falls into it and
    unification then pulls r_i along its own swarm (measured: two hexagonal patches
    2.5 d_u apart never merged; see docs/controller.md).

    Args:
        neighbors: (N, K, 2) or (N, 2K) relative positions (robot frame); mask: (N, K);
        goal: (N, 2) or (2,) G.

    Returns:
        A ``Unification`` (robot frame).
    """
    z, m = _as_neighbors(neighbors, mask)
    g = _as_directions(goal, len(z))
    f = _frame(z, m, g, _EPS * d_u)
    o = None if other is None else np.asarray(other, dtype=bool)
    u = _unification(f, half_angle, d_u, du_tolerance, step_tolerance, o)
    rows = np.arange(len(z))
    tri = Triangle(_real(u.p_s1 * g), _real(u.p_s2 * g), u.s1, u.s2, _real(u.target * g))
    return Unification(
        tri, u.ok, _real(z[rows, u.i_ref]), _real(z[rows, u.i_rn]), _real(z[rows, u.i_ln]), u.du
    )


# ---- the policy -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerChoices:
    """The open points of the paper, settled as parameters (``docs/controller.md``).

    Attributes:
        area_half_angle: half-angle of A(G) (and of A(U)), degrees, in (0, 180].
        partition_half_angle: half-angle of A(|f|max), degrees, in (0, 180]; None: the
            same as ``area_half_angle``.
        forward_half_angle: half-angle of the forward field in which obstacles trigger
            partition and passageways are sought, degrees, in (0, 180].
        free_fraction: a lidar ray is free when its range >= free_fraction·SB, in (0, 1].
        du_tolerance: a robot is "at d_u" (D_u of unification) when |dist − d_u| <=
            du_tolerance·d_u, in (0, 0.5).
        step_tolerance: slack on unification's 60° steps, degrees, in [0, 30).
        link_factor: robots at most link_factor·d_u apart are linked when recognising
            another swarm, > 0.
        min_other_swarm: robots of another component needed to recognise another swarm.
        isolated: what a robot that sees nobody does: "goal" (move toward p_v at full speed,
            i.e. along G or f_max) or "stay".
        navigation: how the swarm advances toward the goal: "literal" (p_ti only: measured,
            the swarm stops or retreats), "leader_drift" (only robots whose s1 is the
            virtual point add ``drift`` along their area direction: deadlocks in
            passages) or "drift" (every robot adds it: the default).
        drift: the added motion along G (or f_max), as a fraction of max_step, in [0, 1].
    """

    area_half_angle: float = 95.0
    partition_half_angle: float | None = 60.0
    forward_half_angle: float = 90.0
    free_fraction: float = 1.0
    du_tolerance: float = 0.3
    step_tolerance: float = 15.0
    link_factor: float = 0.5 * (1.0 + _SQRT3)
    min_other_swarm: int = 3
    isolated: str = "goal"
    navigation: str = "drift"
    drift: float = 0.7

    def __post_init__(self) -> None:
        def number(name: str, lo: float, hi: float, lo_open: bool, hi_open: bool) -> None:
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if ok:
                ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
            if not ok:
                lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
                raise ValueError(f"{name} must be a number in {lb}{lo}, {hi}{rb}, got {v!r}")
            object.__setattr__(self, name, float(v))

        number("area_half_angle", 0, 180, True, False)
        if self.partition_half_angle is None:
            object.__setattr__(self, "partition_half_angle", self.area_half_angle)
        number("partition_half_angle", 0, 180, True, False)
        number("forward_half_angle", 0, 180, True, False)
        number("free_fraction", 0, 1, True, False)
        number("du_tolerance", 0, 0.5, True, True)
        number("step_tolerance", 0, 30, False, True)
        number("link_factor", 0, math.inf, True, True)
        number("drift", 0, 1, False, False)
        v = self.min_other_swarm
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise ValueError(f"min_other_swarm must be an int >= 1, got {v!r}")
        if self.isolated not in ISOLATED_MODES:
            raise ValueError(f"isolated must be one of {ISOLATED_MODES}, got {self.isolated!r}")
        if self.navigation not in NAVIGATION_READINGS:
            raise ValueError(
                f"navigation must be one of {NAVIGATION_READINGS}, got {self.navigation!r}"
            )


class LeeChongPolicy:
    """The paper's rule controller as a policy: observation in, action out, per robot.

    Reads ``d_u``, SB, ``d_v``, ``max_step`` and the observation layout from
    ``env.unwrapped.params`` (or ``params=``); keyword ``choices`` are the fields of
    ``ControllerChoices`` (validated: a bad value raises ``ValueError`` naming it).

    ``act(batch)`` maps (N, obs_dim) observations to (N, 2) float32 actions in each robot's
    frame: (p_ti − p_i)/max_step, norm capped at 1. ``__call__`` does the same on the
    PettingZoo dicts. After each call ``last_behavior`` holds the (N,) int8 behaviour codes
    (index into ``BEHAVIORS``, also ``policy.behaviors``). The policy has no state between
    calls besides that record.

    Example:
        >>> env = flocking_v0.parallel_env(scenario="fig7")
        >>> policy = LeeChongPolicy(env)
        >>> obs, _ = env.reset(seed=0)
        >>> obs, *_ = env.step(policy(obs))
    """

    behaviors: tuple[str, ...] = BEHAVIORS

    def __init__(
        self, env: Any = None, *, params: FlockingParams | None = None, **choices: Any
    ) -> None:
        if params is None:
            if env is None:
                raise ValueError("LeeChongPolicy needs an env or params=")
            params = env.unwrapped.params
        if not isinstance(params, FlockingParams):
            raise ValueError(f"params must be a FlockingParams, got {type(params).__name__}")
        names = {f.name for f in dataclasses.fields(ControllerChoices)}
        unknown = sorted(set(choices) - names)
        if unknown:
            raise ValueError(f"unknown controller choice(s) {unknown}; allowed: {sorted(names)}")
        self.params = params
        self.choices = ControllerChoices(**choices)
        self.layout: ObservationLayout = params.layout
        self.last_behavior = np.zeros(0, dtype=np.int8)

    def targets(self, batch: ArrayLike) -> tuple[FloatArray, NDArray[np.int8]]:
        """Each robot's target p_ti (robot frame, (N, 2)) and its behaviour code (N,)."""
        obs = np.asarray(batch, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.layout.size:
            raise ValueError(f"batch must have shape (N, {self.layout.size}), got {obs.shape}")
        p, c = self.params, self.choices
        n = len(obs)
        eps = _EPS * p.d_u
        z = _complex(obs[:, self.layout.neighbors].reshape(n, -1, 2))
        mask = obs[:, self.layout.neighbor_mask] > 0.5
        g = _as_directions(obs[:, self.layout.goal], n)
        half = math.radians(c.area_half_angle)

        pw = _passageways(
            obs[:, self.layout.lidar],
            # What find_passageways makes of the G it is given: normalising a unit vector
            # again can change its last bit, and the frames below are built on this one.
            _unit_directions(g),
            float(p.sensing_radius),
            math.radians(c.forward_half_angle),
            c.free_fraction,
        )
        # The area direction: f_max for robots that see an obstacle ahead, else G (Fig. 2).
        direction = pw.direction
        f = _frame(z, mask, direction, eps)
        assert c.partition_half_angle is not None  # filled in by ControllerChoices
        halves = np.where(pw.obstacle_ahead, math.radians(c.partition_half_angle), half)
        _, _, s1, _, target_d = _sector_rule(f, halves, p.d_u, p.d_v)
        target = target_d * direction
        has_robot = mask.any(axis=1)
        codes = np.where(pw.obstacle_ahead, PARTITION, MAINTENANCE).astype(np.int8)

        # Unification only where no obstacle is seen and another swarm is (Fig. 2).
        rows = (~pw.obstacle_ahead & has_robot).nonzero()[0]
        if len(rows):
            seen, other = _other_swarm(
                z[rows], mask[rows], c.link_factor * p.d_u, c.min_other_swarm
            )
            rows, other = rows[seen], other[seen]
        if len(rows):
            # For these robots direction = G, so f is already their goal frame.
            fg = f.take(rows)
            uni = _unification(
                fg, half, p.d_u, c.du_tolerance, math.radians(c.step_tolerance), other
            )
            rows_ok = rows[uni.ok]
            target[rows_ok] = uni.target[uni.ok] * g[rows_ok]
            codes[rows_ok] = UNIFICATION

        if c.navigation != "literal" and c.drift > 0:
            pushed = has_robot if c.navigation == "drift" else has_robot & (s1 == VIRTUAL)
            target = target + np.where(pushed, (c.drift * p.max_step) * direction, 0.0)

        isolated = ~has_robot
        codes[isolated] = ISOLATED
        # An isolated robot heads for p_v (along G, or f_max near an obstacle) or stays.
        target[isolated] = 0.0 if c.isolated == "stay" else p.d_v * direction[isolated]
        return _real(target), codes

    def act(self, batch: ArrayLike) -> NDArray[np.float32]:
        """(N, obs_dim) observations -> (N, 2) float32 actions (fraction of max_step)."""
        target, codes = self.targets(batch)
        action = target / self.params.max_step
        norm = _norm(action)
        action = action / np.maximum(norm, 1.0)[:, None]
        self.last_behavior = codes
        return action.astype(np.float32)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """PettingZoo observation dict -> action dict with the same keys."""
        keys = list(observations)
        if not keys:
            self.last_behavior = np.zeros(0, dtype=np.int8)
            return {}
        # One np.array call builds the float64 batch directly (np.stack of N small arrays,
        # then a cast, costs several times more at N = 100).
        values = list(observations.values())
        error: ValueError | None = None
        try:
            batch = np.array(values, dtype=np.float64)
        except ValueError as err:  # ragged shapes, or values that are not numbers
            error, batch = err, np.empty(0)
        if batch.ndim != 2:
            shapes = {k: np.shape(v) for k, v in zip(keys, values)}
            odd = next((k for k in keys if shapes[k] != shapes[keys[0]]), None)
            if odd is None and len(shapes[keys[0]]) == 1 and error is not None:
                raise error  # the shapes are fine: numpy's own message says what is wrong
            seen = f"{keys[0]} has shape {shapes[keys[0]]}"
            if odd is not None:
                seen += f", {odd} has shape {shapes[odd]}"
            raise ValueError(
                f"observations must be one 1-D array per agent, all of the same length; {seen}"
            ) from error
        return dict(zip(keys, self.act(batch)))
