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
    """(...) complex -> (..., 2) real points."""
    return np.stack([z.real, z.imag], axis=-1)


def _cunit(z: ComplexArray, fallback: ComplexArray | complex, eps: float) -> ComplexArray:
    """z / |z|, or ``fallback`` where |z| <= eps (a zero vector has no direction)."""
    r = np.abs(z)
    ok = r > eps
    return np.where(ok, z / np.where(ok, r, 1.0), fallback)


def _norm(v: FloatArray) -> FloatArray:
    """Euclidean norm over the last axis of real (..., 2) vectors."""
    return np.hypot(v[..., 0], v[..., 1])


def _tie_key(angle: FloatArray) -> FloatArray:
    """A fixed order on directions (signed angles from the reference direction), used only
    to break exact ties. Its one discontinuity is at a generic angle (``_TIE_CUT``), not at
    0 or ±π where mirror-symmetric or lattice configurations put candidates, so float
    rounding never flips it; mirror pairs ±a (a < 143°) go to the clockwise one, -a."""
    return np.mod(angle - _TIE_CUT, 2 * math.pi)


def _pick(
    cost: FloatArray, eligible: BoolArray, angle: FloatArray, tol: float
) -> tuple[IntArray, BoolArray]:
    """Per row, the eligible slot of least cost; near-ties (within ``tol``) are broken by
    ``_tie_key(angle)``.

    Returns (slot index (N,), found (N,)). Rows with no eligible slot get index 0 and
    found False. Breaking ties by a geometric key (not by slot order) keeps the policy
    invariant under permutations of the slots and equivariant under rotations.
    """
    c = np.where(eligible, cost, np.inf)
    best = c.min(axis=1, keepdims=True)
    key = np.where(c <= best + tol, _tie_key(angle), np.inf)
    return np.argmin(key, axis=1), np.isfinite(best[:, 0])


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
    d = np.broadcast_to(np.asarray(direction, dtype=np.float64), (n, 2))
    return _cunit(_complex(d), 1.0 + 0j, 1e-12)


class _Frame(NamedTuple):
    """Neighbours seen in the frame whose x axis is a reference direction (G or f_max)."""

    w: ComplexArray  # (N, K) positions in that frame
    r: FloatArray  # (N, K) distances
    angle: FloatArray  # (N, K) signed angle from the direction, (-π, π], ccw > 0
    valid: BoolArray  # (N, K) visible and not coincident with p_i (no direction)


def _frame(z: ComplexArray, mask: BoolArray, direction: ComplexArray, eps: float) -> _Frame:
    w = z * np.conj(direction)[:, None]
    r = np.abs(w)
    return _Frame(w, r, np.angle(w), mask & (r > eps))


def _sector_rule(
    f: _Frame, half_angle: float | FloatArray, d_u: float, d_v: float
) -> tuple[ComplexArray, ComplexArray, IntArray, IntArray, ComplexArray]:
    """``sector_rule`` in the direction's frame: (p_s1, p_s2, s1, s2, target).

    ``half_angle`` is a scalar or one value per robot (N,).
    """
    n, k = f.r.shape
    rows = np.arange(n)
    tie = _TIE * d_u
    half = np.broadcast_to(np.asarray(half_angle, dtype=np.float64), (n,))
    area = f.valid & (np.abs(f.angle) <= half[:, None] + 1e-9)
    i1, found1 = _pick(f.r, area, f.angle, tie)
    s1w = np.where(found1, f.w[rows, i1], d_v)  # else p_v, at d_v along the direction
    cost = np.abs(f.w - s1w[:, None]) + f.r
    eligible = f.valid & ~((np.arange(k)[None, :] == i1[:, None]) & found1[:, None])
    i2, found2 = _pick(cost, eligible, f.angle, tie)
    s2w = np.where(found2, f.w[rows, i2], d_v)  # a lone s1 completes its triangle with p_v
    target = _phi(s1w, s2w, 0.0, d_u, 1.0 + 0j)
    nobody = ~found1 & ~found2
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


def _gaps_in_field(
    ranges: FloatArray, dirs: ComplexArray, field: BoolArray, free: BoolArray, sb: float
) -> tuple[IntArray, IntArray, FloatArray, ComplexArray]:
    """The runs of free rays inside ``field`` (rays of a ring already rolled so the field is
    contiguous; ``dirs`` their unit directions as complex numbers), with their bounding
    points. Returns (robot, rank of the run in its row, width, centre) per run."""
    n_rays = ranges.shape[1]
    open_ = field & free
    before = np.zeros_like(open_)
    before[:, 1:] = open_[:, :-1]
    after = np.zeros_like(open_)
    after[:, :-1] = open_[:, 1:]
    starts = open_ & ~before
    ends = open_ & ~after
    robot, j0 = np.nonzero(starts)  # row-major: runs come in the same order in both
    _, j1 = np.nonzero(ends)
    rank = np.cumsum(starts, axis=1)[robot, j0] - 1

    def bound(j_edge: IntArray, j_out: IntArray) -> ComplexArray:
        # The run is closed by the obstacle on the next ray out if there is one (a hit point);
        # else by the SB edge on its outermost free ray ("an obstacle and the SB edge").
        j_out = j_out % n_rays
        hit = ~free[robot, j_out]
        p_hit = ranges[robot, j_out] * dirs[robot, j_out]
        return np.where(hit, p_hit, sb * dirs[robot, j_edge])

    right = bound(j0, j0 - 1)  # clockwise side
    left = bound(j1, j1 + 1)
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
    n, n_rays = r.shape
    gc = _as_directions(goal, n)
    g = _real(gc)
    sb = float(sensing_radius)
    eps = 1e-6 * sb
    step = 2 * math.pi / n_rays
    ray, base = _ray_tables(n_rays)
    cos_fwd = math.cos(forward_half_angle) - 1e-9
    forward_all = (ray[None, :] * np.conj(gc)[:, None]).real >= cos_fwd
    obstacle_ahead: BoolArray = np.asarray((forward_all & (r < sb - eps)).any(axis=1))

    # Robots that see no obstacle ahead keep G; the rest is computed for the others only.
    direction = g.copy()
    ok = np.zeros(n, dtype=bool)
    mag, w, d = np.zeros(n), np.zeros(n), np.zeros(n)
    rows = np.flatnonzero(obstacle_ahead)
    m = len(rows)
    robot, width, dist = np.zeros(0, dtype=np.intp), np.zeros(0), np.zeros(0)
    center, magnitude = np.zeros((0, 2)), np.zeros(0)
    if m:
        gr = gc[rows]
        # Roll each ring so the ray nearest G sits in the middle: the forward field is then
        # a contiguous block of indices and runs never wrap. Geometry is done in the goal
        # frame (G = +x): ray j of the rolled ring points at (j - L/2)·step - δ from G.
        g_angle = np.angle(gr)
        shift = np.rint(g_angle / step).astype(np.intp)
        order = (shift[:, None] + np.arange(n_rays)[None, :] - n_rays // 2) % n_rays
        ranges = np.clip(np.take_along_axis(r[rows], order, axis=1), 0.0, sb)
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
        best = np.argmin(np.where(near, order_key, np.inf), axis=1)
        lookup = np.full((m, n_runs), -1, dtype=np.intp)
        lookup[robot, rank] = np.arange(len(robot))
        pick = lookup[np.arange(m), best]
        found &= pick >= 0
        safe = np.where(found, pick, 0)
        # Where nothing is found: the most open forward ray (ties: the one closest to G).
        open_key = np.where(forward, ranges + 1e-6 * dirs.real, -np.inf)
        fav = dirs[np.arange(m), np.argmax(open_key, axis=1)]
        if len(robot):
            fav = np.where(found, _cunit(cz[safe], fav, eps), fav)
            mag[rows] = np.where(found, magnitude[safe], 0.0)
            w[rows] = np.where(found, width[safe], 0.0)
            d[rows] = np.where(found, dist[safe], 0.0)
        direction[rows] = _real(fav * gr)
        ok[rows] = found
        center = _real(cz * gr[robot])
        robot = rows[robot]
    return Passageways(
        obstacle_ahead=obstacle_ahead,
        found=ok,
        direction=direction,
        magnitude=mag,
        width=w,
        distance=d,
        gap_robot=robot,
        gap_width=width,
        gap_distance=dist,
        gap_center=center,
        gap_magnitude=magnitude,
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
    n, k = m.shape
    # Single precision is plenty for a link test at ~1 d_u and halves the (N, K+1, K+1) work.
    nodes = np.concatenate([np.zeros((n, 1), np.complex64), z.astype(np.complex64)], axis=1)
    valid = np.concatenate([np.ones((n, 1), dtype=bool), m], axis=1)
    adj = np.abs(nodes[:, :, None] - nodes[:, None, :]) <= link_distance
    adj &= valid[:, :, None]
    adj &= valid[:, None, :]
    hop = adj.astype(np.float32)  # has self-loops, so reach only grows
    # Breadth-first growth from r_i (node 0), one link per round, until nothing changes.
    reach = hop[:, :1, :]
    for _ in range(k):
        grown = np.minimum(np.matmul(reach, hop), 1.0)
        if np.array_equal(grown, reach):
            break
        reach = grown
    other = m & (reach[:, 0, 1:] < 0.5)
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
    two_pi = 2 * math.pi
    reach = math.pi / 3 + step_tolerance
    du = f.valid & (np.abs(f.r - d_u) <= du_tolerance * d_u)
    # p_ref: least |angle| to G; mirror-image ties go by _tie_key (the clockwise one).
    i_ref, has_du = _pick(np.abs(f.angle), du, f.angle, _ANGLE_TIE)
    a_ref = f.angle[rows, i_ref]
    # The 60° walks, without a loop: sort D_u by angle counter-clockwise from p_ref; the
    # counter-clockwise walk stops at the first gap wider than 60° (+ tolerance) between
    # consecutive members, the clockwise walk (from p_ref downward through the wrap) at the
    # last. Stepping to the farthest member within reach, as the paper's walk does, never
    # crosses such a gap and never stops before one, so the end points are the same.
    offset = np.mod(f.angle - a_ref[:, None], two_pi)  # (N, K), ccw from p_ref
    member_off = np.where(du, offset, 2 * two_pi)
    order = np.argsort(member_off, axis=1)
    sorted_off = np.take_along_axis(member_off, order, axis=1)
    count = du.sum(axis=1)
    cols = np.arange(k)[None, :]
    nxt = np.concatenate([sorted_off[:, 1:], np.full((n, 1), 2 * two_pi)], axis=1)
    gap = np.where(cols == (count - 1)[:, None], two_pi - sorted_off, nxt - sorted_off)
    big = (gap > reach) & (cols < count[:, None])
    closed = ~big.any(axis=1)  # the chain goes all round: r_i has no free side
    j_first = np.argmax(big, axis=1)
    j_last = k - 1 - np.argmax(big[:, ::-1], axis=1)
    i_ln = order[rows, j_first]
    ln_off = sorted_off[rows, j_first]
    wrap = j_last >= count - 1  # the open side is just clockwise of p_ref: p_rn = p_ref
    j_rn = np.minimum(j_last + 1, k - 1)
    i_rn = np.where(wrap, i_ref, order[rows, j_rn])
    rn_off = np.where(wrap, two_pi, sorted_off[rows, j_rn])
    in_arc = (offset <= ln_off[:, None] + 1e-9) | (offset >= rn_off[:, None] - 1e-9)
    area = f.valid & (np.abs(f.angle) <= half_angle + 1e-9) & ~in_arc & ~du
    if other is not None:
        area &= other
    i1, found1 = _pick(f.r, area, f.angle, _TIE * d_u)
    ok = has_du & ~closed & found1
    p_s1 = f.w[rows, i1]
    p_rn, p_ln = f.w[rows, i_rn], f.w[rows, i_ln]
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
    (index into ``BEHAVIORS``). The policy has no state between calls besides that record.

    Example:
        >>> env = flocking_v0.parallel_env(scenario="fig7")
        >>> policy = LeeChongPolicy(env)
        >>> obs, _ = env.reset(seed=0)
        >>> obs, *_ = env.step(policy(obs))
    """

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

        pw = find_passageways(
            obs[:, self.layout.lidar],
            _real(g),
            sensing_radius=p.sensing_radius,
            forward_half_angle=math.radians(c.forward_half_angle),
            free_fraction=c.free_fraction,
        )
        # The area direction: f_max for robots that see an obstacle ahead, else G (Fig. 2).
        direction = _complex(pw.direction)
        f = _frame(z, mask, direction, eps)
        assert c.partition_half_angle is not None  # filled in by ControllerChoices
        halves = np.where(pw.obstacle_ahead, math.radians(c.partition_half_angle), half)
        _, _, s1, _, target_d = _sector_rule(f, halves, p.d_u, p.d_v)
        target = target_d * direction
        has_robot = mask.any(axis=1)
        codes = np.where(pw.obstacle_ahead, PARTITION, MAINTENANCE).astype(np.int8)

        # Unification only where no obstacle is seen and another swarm is (Fig. 2).
        rows = np.flatnonzero(~pw.obstacle_ahead & has_robot)
        if len(rows):
            seen, other = detects_other_swarm(
                _real(z[rows]),
                mask[rows],
                link_distance=c.link_factor * p.d_u,
                min_size=c.min_other_swarm,
            )
            rows, other = rows[seen], other[seen]
        if len(rows):
            # For these robots direction = G, so f is already their goal frame.
            fg = _Frame(f.w[rows], f.r[rows], f.angle[rows], f.valid[rows])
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
        actions = self.act(np.stack([observations[a] for a in keys]))
        return dict(zip(keys, actions))
