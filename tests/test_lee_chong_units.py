"""Unit tests of the rule controller (the package baselines/lee_chong) on hand-built input.

The rules are tested through the kernels the policy itself runs (complex points in the frame
of the area direction); the helpers below only convert the tests' real (x, y) points. Every
observation is built by ``make_obs`` from world-frame positions, exactly as the environment
lays it out (``FlockingParams.layout``), so no test needs the environment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import lee_chong as lc
from baselines.lee_chong import (
    BEHAVIORS,
    ISOLATED,
    MAINTENANCE,
    NO_ROBOT,
    PARTITION,
    UNIFICATION,
    VIRTUAL,
    ControllerChoices,
    LeeChongPolicy,
    detects_other_swarm,
)
from baselines.lee_chong.algorithm1 import phi_interaction
from baselines.lee_chong.geometry import (
    EPS,
    NeighborFrame,
    as_complex,
    as_points,
    neighbor_frame,
    unit_directions,
)
from baselines.lee_chong.maintenance import Triangle, sector_rule
from baselines.lee_chong.partition import Passageways, find_passageways
from baselines.lee_chong.unification import Unification, other_swarm_slots, unification_rule
from swarm_env.params import FlockingParams

SQ3 = math.sqrt(3.0)
PARAMS = FlockingParams(scenario="open")
K, L, SB = PARAMS.n_neighbors, PARAMS.n_lidar_rays, PARAMS.sensing_radius
RAY = 2 * math.pi / L


def rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def make_obs(
    others: np.ndarray | list,
    robot: tuple[float, float] = (0.0, 0.0),
    goal: tuple[float, float] = (1.0, 0.0),
    lidar: np.ndarray | None = None,
    frame_angle: float = 0.0,
    params: FlockingParams = PARAMS,
) -> np.ndarray:
    """One observation row from world-frame positions, laid out as ``params.layout``.

    The robot's frame has its x axis at ``frame_angle`` (world); neighbours within SB are
    kept, nearest first, at most K; ``lidar`` is given in the robot's frame (SB = none).
    """
    layout = params.layout
    row = np.zeros(layout.size, dtype=np.float32)
    to_local = rot(-frame_angle)
    g = np.asarray(goal, dtype=float)
    row[layout.goal] = to_local @ (g / np.linalg.norm(g))
    pts = np.asarray(others, dtype=float).reshape(-1, 2)
    rel = (pts - np.asarray(robot)) @ to_local.T
    d = np.linalg.norm(rel, axis=1)
    keep = d <= params.sensing_radius
    rel, d = rel[keep], d[keep]
    rel = rel[np.argsort(d, kind="stable")][: params.n_neighbors]
    nb = np.zeros(2 * params.n_neighbors, dtype=np.float32)
    nb[: 2 * len(rel)] = rel.ravel()
    row[layout.neighbors] = nb
    mask = np.zeros(params.n_neighbors, dtype=np.float32)
    mask[: len(rel)] = 1.0
    row[layout.neighbor_mask] = mask
    row[layout.lidar] = params.sensing_radius if lidar is None else lidar
    return row


def hex_patch(radius: float = 3.6) -> np.ndarray:
    """Triangular-lattice points of spacing 1 within ``radius`` of the origin (origin left out)."""
    pts = [
        (i + 0.5 * j, j * SQ3 / 2) for i in range(-6, 7) for j in range(-6, 7) if (i, j) != (0, 0)
    ]
    p = np.array(pts)
    return p[np.linalg.norm(p, axis=1) <= radius]


def directions(direction: object, n: int) -> np.ndarray:
    """(2,) or (N, 2) real directions -> (N,) complex unit directions, as the policy has G."""
    d = np.broadcast_to(np.asarray(direction, dtype=float), (n, 2))
    return unit_directions(as_complex(d))


def frame_of(
    neighbors: np.ndarray, mask: object, direction: object, d_u: float = 1.0
) -> tuple[NeighborFrame, np.ndarray]:
    """The kernels' input from real (N, K, 2) neighbours, (N, K) mask and a direction: the
    frame of that direction, and the (N,) complex direction (for turning results back)."""
    nb = np.asarray(neighbors, dtype=float)
    d = directions(direction, len(nb))
    visible = np.asarray(mask) > 0.5
    return neighbor_frame(as_complex(nb), visible, d, EPS * d_u), d


def phi(
    p_s1: object,
    p_s2: object,
    p_i: object = (0.0, 0.0),
    d_u: float = 1.0,
    fallback: object = (1.0, 0.0),
) -> np.ndarray:
    """ALGORITHM-1 on real (..., 2) points (the kernel takes complex ones)."""
    s1, s2, pi, fb = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (p_s1, p_s2, p_i, fallback))
    )
    return as_points(
        phi_interaction(as_complex(s1), as_complex(s2), as_complex(pi), d_u, as_complex(fb))
    )


def sector(
    neighbors: np.ndarray, mask: object, direction: object, half_angle: float
) -> tuple[Triangle, np.ndarray]:
    """``sector_rule`` with d_u = 1, d_v = 1.2; the triangle, and its target in the robot
    frame (real)."""
    frame, d = frame_of(neighbors, mask, direction)
    tri = sector_rule(frame, half_angle, 1.0, 1.2)
    return tri, as_points(tri.target * d)


def passageways(lidar: np.ndarray, goal: object = (1.0, 0.0)) -> Passageways:
    """``find_passageways`` with the policy's default forward field and free fraction."""
    r = np.asarray(lidar, dtype=float)
    return find_passageways(r, directions(goal, len(r)), SB, math.pi / 2, 1.0)


def favourite(pw: Passageways, robot: int) -> int:
    """The index of ``robot``'s favourite passageway (it must have an obstacle ahead)."""
    (i,) = np.flatnonzero(pw.ahead_rows == robot)
    assert pw.found[i]
    return int(pw.favourite[i])


def unify(
    neighbors: np.ndarray, mask: object, goal: object, half_angle: float
) -> tuple[Unification, np.ndarray]:
    """``unification_rule`` with the default tolerances; the result, and the (N,) complex
    G (its points are in the goal frame)."""
    frame, g = frame_of(neighbors, mask, goal)
    return unification_rule(frame, half_angle, 1.0, 0.3, math.radians(15.0), None), g


def policy(**choices: object) -> LeeChongPolicy:
    return LeeChongPolicy(params=PARAMS, **choices)


def lyapunov(p: np.ndarray) -> float:
    """Σ_i f_l,i (paper eq. 5) of a triangle p (3, 2); α in radians, d_r = 1/√3."""
    total = 0.0
    ct = p.mean(axis=0)
    for i in range(3):
        u, v = p[(i + 1) % 3] - p[i], p[(i + 2) % 3] - p[i]
        alpha = math.acos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))
        d = float(np.linalg.norm(p[i] - ct))
        total += 0.5 * (d - 1 / SQ3) ** 2 + 0.5 * (math.pi / 3 - alpha) ** 2
    return total


# ---- ALGORITHM-1 -----------------------------------------------------------------------------
@pytest.mark.parametrize("theta", [0.0, 0.3, 1.7, -2.5])
def test_phi_equilateral_configuration_is_a_fixed_point(theta: float) -> None:
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, SQ3 / 2]]) @ rot(theta).T + [2.0, -1.0]
    for i in range(3):
        target = phi(tri[(i + 1) % 3], tri[(i + 2) % 3], tri[i])
        np.testing.assert_allclose(target, tri[i], atol=1e-12)


def test_phi_picks_the_normal_on_p_i_side() -> None:
    s1, s2 = np.array([-0.5, 1.0]), np.array([0.5, 1.0])
    # Robot below the line y = 1: the target is the apex below, at height √3/2·d_u.
    below = phi(s1, s2, [0.0, -3.0])
    above = phi(s1, s2, [0.0, 5.0])
    fixed_below = np.array([0.0, 1.0 - SQ3 / 2])
    # The centroid moves with p_i, so test the direction: each target is on p_i's side.
    assert below[1] < 1.0 < above[1]
    np.testing.assert_allclose(phi(s1, s2, fixed_below), fixed_below, atol=1e-12)
    # The fixed point for fixed neighbours is the isosceles apex at height √3/2 d_u, whatever
    # |p_s1 - p_s2| is (paper §3: "each robot attempts to form an isosceles triangle").
    wide1, wide2 = np.array([-1.0, 0.0]), np.array([1.0, 0.0])
    apex = np.array([0.0, SQ3 / 2])
    np.testing.assert_allclose(phi(wide1, wide2, apex), apex, atol=1e-12)


def test_phi_vectorised_and_scales_with_d_u() -> None:
    rng = np.random.default_rng(0)
    s1, s2, pi = rng.normal(size=(3, 50, 2))
    batch = phi(s1, s2, pi, d_u=2.0)
    one = np.array([phi(a, b, c, d_u=2.0) for a, b, c in zip(s1, s2, pi)])
    np.testing.assert_allclose(batch, one)
    # Equilateral of side 2 is the fixed point for d_u = 2.
    tri = 2.0 * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, SQ3 / 2]])
    np.testing.assert_allclose(phi(tri[1], tri[2], tri[0], d_u=2.0), tri[0], atol=1e-12)


@pytest.mark.parametrize("capped", [False, True])
def test_three_robots_converge_to_equilateral_and_lyapunov_decreases(capped: bool) -> None:
    rng = np.random.default_rng(7 + capped)
    for _ in range(40):
        while True:  # a random non-degenerate triangle
            p = rng.uniform(-2.0, 2.0, (3, 2))
            sides = np.linalg.norm(p - p[[1, 2, 0]], axis=1)
            cosines = [
                (p[(i + 1) % 3] - p[i])
                @ (p[(i + 2) % 3] - p[i])
                / (np.linalg.norm(p[(i + 1) % 3] - p[i]) * np.linalg.norm(p[(i + 2) % 3] - p[i]))
                for i in range(3)
            ]
            if sides.min() > 0.3 and max(cosines) < math.cos(math.radians(15)):
                break
        values = [lyapunov(p)]
        for _ in range(300):
            step = phi(p[[1, 2, 0]], p[[2, 0, 1]], p) - p  # synchronous
            if capped:
                norm = np.linalg.norm(step, axis=1, keepdims=True)
                step = step / np.maximum(norm / PARAMS.max_step, 1.0)
            p = p + step
            values.append(lyapunov(p))
        sides = np.linalg.norm(p - p[[1, 2, 0]], axis=1)
        np.testing.assert_allclose(sides, 1.0, atol=1e-6)
        assert np.all(np.diff(values) <= 1e-12), "f_l (eq. 5) must not increase"
        assert values[-1] < 1e-10 < values[0]


def test_phi_degenerate_inputs_are_finite() -> None:
    # Collinear: p_i on the line; the paper's literal normal (+π/2 from p_s1→p_s2) is used.
    t = phi([1.0, 0.0], [2.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(t, [1.0, 1 / SQ3])
    # s1 = s2: the normal points from them to p_i.
    t = phi([1.0, 0.0], [1.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(t, [2 / 3 - 1 / SQ3, 0.0])
    # All three coincide: the fallback direction.
    t = phi([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], fallback=[0.0, 1.0])
    np.testing.assert_allclose(t, [0.0, 1 / SQ3])


# ---- maintenance (§4.1) ----------------------------------------------------------------------
def test_maintenance_s1_is_nearest_in_goal_area_and_s2_shortest_path() -> None:
    nb = np.array(
        [
            [-0.8, 0.0],  # nearest of all, but behind: not in A(G)
            [1.0, 0.9],  # in A(G) (42°), distance 1.35
            [1.3, -0.2],  # in A(G) (9°), distance 1.32: s1
            [0.6, -1.1],  # path s1 -> this -> p_i: |(0.7, 0.9)| + 1.25 = 2.39
            [0.5, -0.9],  # -61°, outside A(G); path 1.06 + 1.03 = 2.09: s2 (shortest)
        ]
    )
    tri, target = sector(nb[None], np.ones((1, 5)), [1.0, 0.0], math.radians(60))
    assert tri.s1[0] == 2 and tri.s2[0] == 4
    np.testing.assert_allclose(target[0], phi(nb[2], nb[4]))


def test_maintenance_without_robot_in_goal_area_uses_virtual_point() -> None:
    nb = np.array([[0.0, 1.0], [-0.9, 0.5], [0.0, -1.1], [-1.0, -1.0]])
    tri, target = sector(nb[None], np.ones((1, 4)), [1.0, 0.0], math.radians(60))
    assert tri.s1[0] == VIRTUAL
    np.testing.assert_allclose(as_points(tri.p_s1)[0], [1.2, 0.0])
    # s2 minimises |p_v - q| + |q|: (0, 1) gives 1.562 + 1 = 2.562, (0, -1.1) gives 2.728.
    assert tri.s2[0] == 0
    # The front robot advances only a few hundredths of d_u (docs/controller.md, §2).
    assert 0.0 < target[0, 0] < 0.05


def test_goal_area_half_angle_decides_membership() -> None:
    nb = np.array([[1.0, 1.0]])  # 45° from G
    wide, _ = sector(nb[None], np.ones((1, 1)), [1.0, 0.0], math.radians(50))
    narrow, _ = sector(nb[None], np.ones((1, 1)), [1.0, 0.0], math.radians(40))
    assert wide.s1[0] == 0 and wide.s2[0] == VIRTUAL  # a lone s1 is completed by p_v
    assert narrow.s1[0] == VIRTUAL and narrow.s2[0] == 0


def test_sector_rule_follows_its_direction_and_masks_unused_slots() -> None:
    nb = np.array([[0.0, 1.0], [0.0, -1.0], [5.0, 5.0]])  # slot 2 unused (mask 0)
    tri, _ = sector(nb[None], [[1, 1, 0]], [0.0, 1.0], math.radians(30))
    assert tri.s1[0] == 0 and tri.s2[0] == 1
    nobody, target = sector(nb[None], [[0, 0, 0]], [0.0, 1.0], math.radians(30))
    assert nobody.s1[0] == VIRTUAL and nobody.s2[0] == NO_ROBOT
    np.testing.assert_allclose(target[0], [0.0, 1.2])


# ---- partition (§4.2) ------------------------------------------------------------------------
def ring(blocked: dict[int, float]) -> np.ndarray:
    r = np.full(L, SB)
    for k, v in blocked.items():
        r[k % L] = v
    return r


def test_passageway_between_two_obstacles() -> None:
    # Hits at range 2 on rays -8..-3 and 3..8 (|angle| 33.75°..90°); rays -2..2 free.
    lidar = ring({k: 2.0 for k in [*range(-8, -2), *range(3, 9)]})
    pw = passageways(lidar[None])
    assert pw.obstacle_ahead[0]
    assert len(pw.owner) == 1
    best = favourite(pw, 0)
    half = 3 * RAY
    np.testing.assert_allclose(pw.width[best], 4 * math.sin(half))
    np.testing.assert_allclose(pw.distance[best], 2 * math.cos(half))
    np.testing.assert_allclose(pw.magnitude[best], 2 * math.tan(half))
    np.testing.assert_allclose(as_points(pw.direction)[0], [1.0, 0.0], atol=1e-12)


def test_passageway_between_obstacle_and_sensing_edge() -> None:
    # An obstacle only on the right (rays -8..-1 at 1.5): the gap runs from the hit on ray -1
    # to the SB edge on ray 8 (90°), the edge of the forward field.
    lidar = ring({k: 1.5 for k in range(-8, 0)})
    pw = passageways(lidar[None])
    right = 1.5 * np.array([math.cos(-RAY), math.sin(-RAY)])
    left = np.array([0.0, SB])
    np.testing.assert_allclose(pw.width[favourite(pw, 0)], np.linalg.norm(left - right))
    center = (left + right) / 2
    np.testing.assert_allclose(as_points(pw.direction)[0], center / np.linalg.norm(center))


def test_favourite_passageway_maximises_width_over_distance() -> None:
    # Two gaps: a narrow one ahead-right (rays -3..-2 free) and a wide one ahead-left (2..6).
    blocked = {k: 2.5 for k in range(-8, 9) if not (-3 <= k <= -2 or 2 <= k <= 6)}
    pw = passageways(ring(blocked)[None])
    assert len(pw.owner) == 2
    assert favourite(pw, 0) == np.argmax(pw.magnitude)
    assert pw.direction[0].imag > 0  # the wide gap, on the left
    # A rotated ring with a rotated G gives the rotated answer.
    m = 5
    pw2 = passageways(np.roll(ring(blocked), m)[None], [math.cos(m * RAY), math.sin(m * RAY)])
    np.testing.assert_allclose(
        as_points(pw2.direction)[0], rot(m * RAY) @ as_points(pw.direction)[0], atol=1e-12
    )
    np.testing.assert_allclose(pw2.magnitude, pw.magnitude)


def test_no_obstacle_no_partition_and_wall_ahead_turns_aside() -> None:
    clear = passageways(np.full((1, L), SB))
    assert not clear.obstacle_ahead[0] and len(clear.ahead_rows) == 0
    np.testing.assert_allclose(as_points(clear.direction)[0], [1.0, 0.0])
    # Behind-only obstacles do not count as "ahead".
    behind = passageways(ring({16: 0.5, 15: 0.5})[None])
    assert not behind.obstacle_ahead[0]
    # A wall across the whole forward field (rays -8..8 at 1.0): the ring is searched and
    # the favourite lies behind the wall's ends, on the back half.
    wall = passageways(ring({k: 1.0 / max(math.cos(k * RAY), 0.3) for k in range(-8, 9)})[None])
    assert wall.obstacle_ahead[0]
    favourite(wall, 0)  # found one
    assert wall.direction[0].real < 0.0


def test_passageways_with_touching_obstacle_are_finite() -> None:
    lidar = np.stack(
        [ring({0: 0.0, 1: 0.0, -1: 0.0}), np.zeros(L), ring({k: 0.0 for k in range(9)})]
    )
    pw = passageways(lidar)
    assert pw.obstacle_ahead.all()
    for arr in (pw.direction, pw.magnitude, pw.width, pw.distance, pw.center):
        assert np.all(np.isfinite(arr))
    np.testing.assert_allclose(np.abs(pw.direction), 1.0)
    assert not pw.found[pw.ahead_rows == 1].any()  # enclosed: no passageway at all


# ---- unification (§4.3) ----------------------------------------------------------------------
def boundary_robot_scene(side: float) -> tuple[np.ndarray, np.ndarray]:
    """r_i on the boundary of its swarm; its lattice neighbours lie on the side -side (x<0
    for side=+1), another swarm's robot ahead on the +side. G = +y."""
    own = np.array([[math.cos(a), math.sin(a)] for a in np.radians([90.0, 150.0, 210.0, 270.0])])
    own[:, 0] *= side
    other = np.array([[side * 2.0 * math.cos(math.radians(45)), 2.0 * math.sin(math.radians(45))]])
    return own, other


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_unification_picks_arc_end_toward_other_swarm(side: float) -> None:
    own, other = boundary_robot_scene(side)
    nb = np.concatenate([own, other])
    u, g = unify(nb[None], np.ones((1, 5)), [0.0, 1.0], math.radians(60))
    assert u.ok[0]
    np.testing.assert_allclose(nb[u.ref[0]], [0.0, 1.0], atol=1e-12)
    assert u.du_members[0].tolist() == [True, True, True, True, False]
    # The other swarm is on the right (side +1): walking clockwise from p_ref finds nothing
    # (p_rn = p_ref), walking counter-clockwise reaches the robot straight behind (p_ln).
    arc_end_cw, arc_end_ccw = (u.rn[0], u.ln[0]) if side > 0 else (u.ln[0], u.rn[0])
    np.testing.assert_allclose(nb[arc_end_cw], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(nb[arc_end_ccw], [0.0, -1.0], atol=1e-12)
    assert u.triangle.s1[0] == 4
    p_s2 = as_points(u.triangle.p_s2 * g)[0]
    np.testing.assert_allclose(p_s2, [0.0, 1.0], atol=1e-12)  # the shorter path
    target = as_points(u.triangle.target * g)[0]
    np.testing.assert_allclose(target, phi(other[0], [0.0, 1.0]))


def test_unification_on_hexagon_patch_edge() -> None:
    # r_i on the right edge of a hexagonal patch whose rows run along G = +y (lattice
    # neighbours at 90°, 150°, 210°, 270° on its own side), a second patch to the right.
    # (A small own patch, so the other patch's robots are among the K nearest.)
    patch = hex_patch(2.1) @ np.array([[0.0, 1.0], [1.0, 0.0]])  # swap x, y: rows along y
    own = patch[patch[:, 0] <= 1e-9]
    other = hex_patch(1.1) @ np.array([[0.0, 1.0], [1.0, 0.0]]) + [2.5, 2.0]
    row = make_obs(np.concatenate([own, other]), goal=(0.0, 1.0))
    layout = PARAMS.layout
    nb = row[layout.neighbors].reshape(-1, 2)[None].astype(float)
    mask = row[layout.neighbor_mask][None]
    # The public form on real arrays (as scripts/numba_probe.py calls it).
    seen, which = detects_other_swarm(nb, mask, link_distance=PARAMS.link_distance)
    assert seen[0]
    assert np.all(nb[0, which[0], 0] > 1.0)  # exactly the other patch's robots
    assert which[0].sum() == 3  # its three robots within SB
    u, g = unify(nb, mask, row[layout.goal][None], math.radians(95))
    assert u.ok[0]
    # p_ref is straight ahead; nothing lies 60° clockwise of it (p_rn = p_ref); walking
    # counter-clockwise through 150° and 210° ends straight behind (p_ln).
    np.testing.assert_allclose(nb[0, u.ref[0]], [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(nb[0, u.rn[0]], [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(nb[0, u.ln[0]], [0.0, -1.0], atol=1e-6)
    # A(U) = the part of A(G) right of p_ref: s1 is the other patch's nearest robot there.
    np.testing.assert_allclose(as_points(u.triangle.p_s1 * g)[0], [2.5 - SQ3 / 2, 1.5], atol=1e-6)
    np.testing.assert_allclose(as_points(u.triangle.p_s2 * g)[0], [0.0, 1.0], atol=1e-6)
    pol = policy()
    pol.act(row[None])
    assert pol.last_behavior[0] == UNIFICATION


def test_unification_does_not_apply_inside_a_full_hexagon() -> None:
    nb = hex_patch(1.1)
    u, _ = unify(nb[None], np.ones((1, len(nb))), [0.0, 1.0], math.radians(60))
    assert not u.ok[0]


def test_other_swarm_is_found_by_link_components() -> None:
    own = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])  # a chain: connected through links
    far = np.array([[0.0, 3.0], [0.5, 3.2]])  # 3 d_u away from everything
    nb = as_complex(np.concatenate([own, far])[None])
    visible = np.ones((1, 5), dtype=bool)
    seen, other = other_swarm_slots(nb, visible, PARAMS.link_distance, 1)
    assert seen[0] and other[0].tolist() == [False, False, False, True, True]
    seen3, _ = other_swarm_slots(nb, visible, PARAMS.link_distance, 3)
    assert not seen3[0]
    alone, _ = other_swarm_slots(nb[:, :3], visible[:, :3], PARAMS.link_distance, 1)
    assert not alone[0]
    # A hidden slot links nothing, even where its (stale) position would bridge the gap.
    bridge = as_complex(np.array([[[0.0, 1.2], [0.0, 2.4], [0.5, 2.6]]]))
    _, through = other_swarm_slots(bridge, np.ones((1, 3), dtype=bool), PARAMS.link_distance, 1)
    assert not through[0].any()
    _, hidden = other_swarm_slots(bridge, np.array([[False, True, True]]), PARAMS.link_distance, 1)
    assert hidden[0].tolist() == [False, True, True]


# ---- the policy ------------------------------------------------------------------------------
def scene_rows() -> np.ndarray:
    """Observation rows of assorted robots: lattice, random, near obstacles, degenerate."""
    rng = np.random.default_rng(3)
    rows = []
    lattice = hex_patch(3.6)
    for r in lattice[:6]:  # robots inside a lattice, with many exact distance ties
        rows.append(make_obs(lattice[np.any(lattice != r, axis=1)] - r, goal=(0.3, 1.0)))
    for _ in range(12):
        pts = rng.uniform(-3.0, 3.0, (rng.integers(1, 20), 2))
        lidar = None
        if rng.random() < 0.5:
            k0 = int(rng.integers(0, L))
            lidar = ring(
                {k0 + j: float(rng.uniform(0.2, 3.0)) for j in range(int(rng.integers(1, 10)))}
            )
        rows.append(make_obs(pts, goal=tuple(rng.normal(size=2)), lidar=lidar))
    two_patches = np.concatenate([hex_patch(1.1), hex_patch(1.1) + np.array([2.8, 0.4])])
    rows.append(make_obs(two_patches, goal=(0, 1)))
    return np.stack(rows)


def test_policy_is_invariant_to_neighbor_slot_order() -> None:
    rows = scene_rows()
    layout = PARAMS.layout
    pol = policy()
    base = pol.act(rows)
    base_codes = pol.last_behavior.copy()
    rng = np.random.default_rng(11)
    for _ in range(5):
        perm_rows = rows.copy()
        for r in perm_rows:
            perm = rng.permutation(K)
            nb = r[layout.neighbors].reshape(K, 2)[perm]
            r[layout.neighbors] = nb.ravel()
            r[layout.neighbor_mask] = r[layout.neighbor_mask][perm]
        np.testing.assert_allclose(pol.act(perm_rows), base, atol=1e-6)
        np.testing.assert_array_equal(pol.last_behavior, base_codes)


@pytest.mark.parametrize("m", [1, 3, 8, 13])
def test_policy_is_rotation_equivariant(m: int) -> None:
    layout = PARAMS.layout
    rows = scene_rows()
    theta = m * RAY
    r2 = rot(theta)
    turned = rows.copy()
    turned[:, layout.goal] = rows[:, layout.goal] @ r2.T
    nb = rows[:, layout.neighbors].reshape(len(rows), K, 2) @ r2.T
    turned[:, layout.neighbors] = nb.reshape(len(rows), 2 * K)
    turned[:, layout.lidar] = np.roll(rows[:, layout.lidar], m, axis=1)
    pol = policy()
    base = pol.act(rows)
    codes = pol.last_behavior.copy()
    out = pol.act(turned)
    np.testing.assert_allclose(out, base @ r2.T, atol=1e-5)
    np.testing.assert_array_equal(pol.last_behavior, codes)


def test_degenerate_observations_give_finite_sensible_actions() -> None:
    touching = ring({k: 0.0 for k in range(-3, 4)})
    rows = np.stack(
        [
            make_obs(np.zeros((0, 2))),  # nobody visible
            make_obs([[0.0, 1.0]]),  # one robot beside
            make_obs([[1.0, 0.0]]),  # one robot straight ahead
            make_obs([[1.2, 0.0]]),  # one robot exactly at p_v
            make_obs([[1.0, 0.0], [2.0, 0.0]]),  # on a line with p_i (along G)
            make_obs([[0.0, 1.0], [0.0, 2.0], [0.0, -1.0]]),  # on a line across G
            make_obs([[0.0, 0.0], [0.0, 0.0]]),  # coincident with p_i
            make_obs([[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]),  # coincident with each other
            make_obs([[0.0, 1.0], [0.7, 0.0]], lidar=touching),  # touching an obstacle
            make_obs(np.zeros((0, 2)), lidar=np.zeros(L)),  # alone and enclosed
            make_obs(hex_patch(3.6), lidar=np.full(L, 1e-7)),
        ]
    )
    pol = policy()
    actions = pol.act(rows)
    assert actions.dtype == np.float32 and actions.shape == (len(rows), 2)
    assert np.all(np.isfinite(actions))
    assert np.all(np.linalg.norm(actions, axis=1) <= 1.0 + 1e-6)
    codes = pol.last_behavior
    assert codes[0] == ISOLATED and codes[9] == ISOLATED
    np.testing.assert_allclose(actions[0], [1.0, 0.0], atol=1e-6)  # heads along G
    assert codes[8] == PARTITION and codes[1] == MAINTENANCE
    # A lone robot ahead at d_u: the triangle (p_i, it, p_v) pulls toward d_u, not away.
    assert np.linalg.norm(actions[2]) > 0
    stay = policy(isolated="stay").act(rows[:1])
    np.testing.assert_allclose(stay, 0.0)


def test_action_is_target_over_max_step_capped_at_one() -> None:
    rows = scene_rows()
    pol = policy()
    target, codes = pol.targets(rows)
    actions = pol.act(rows)
    expected = target / PARAMS.max_step
    norm = np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(actions, expected / np.maximum(norm, 1.0), atol=1e-6)
    np.testing.assert_array_equal(codes, pol.last_behavior)
    assert set(np.unique(codes)) <= set(range(len(BEHAVIORS)))


def test_dict_api_keeps_agent_names() -> None:
    rows = scene_rows()[:4]
    obs = {f"robot_{i}": r for i, r in zip([3, 0, 2, 1], rows)}
    pol = policy()
    acts = pol(obs)
    assert list(acts) == list(obs)
    np.testing.assert_allclose(np.stack(list(acts.values())), pol.act(rows))
    assert all(a.shape == (2,) and a.dtype == np.float32 for a in acts.values())
    assert pol({}) == {}


def test_drift_readings_add_motion_along_the_area_direction() -> None:
    rows = scene_rows()
    lit = policy(navigation="literal").targets(rows)[0]
    drift = policy(navigation="drift", drift=0.5).targets(rows)[0]
    codes = policy().targets(rows)[1]
    g = rows[:, PARAMS.layout.goal]
    g = g / np.linalg.norm(g, axis=1, keepdims=True)
    plain = codes == MAINTENANCE
    np.testing.assert_allclose(drift[plain] - lit[plain], 0.05 * g[plain], atol=1e-9)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("area_half_angle", 0.0),
        ("area_half_angle", 200.0),
        ("forward_half_angle", -1.0),
        ("free_fraction", 1.5),
        ("du_tolerance", 0.5),
        ("step_tolerance", 30.0),
        ("link_factor", float("nan")),
        ("min_other_swarm", 0),
        ("isolated", "wander"),
        ("navigation", "teleport"),
        ("drift", 2.0),
        ("drift", True),
        ("drift", np.True_),
        ("drift", "0.5"),
        ("min_other_swarm", 2.0),
        ("min_other_swarm", np.bool_(True)),
        ("partition_half_angle", np.float32(np.inf)),
    ],
)
def test_bad_choices_raise_value_error_naming_them(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        policy(**{name: value})


def test_numpy_scalar_choices_are_accepted_as_python_numbers() -> None:
    # The shared checks of swarm_env.checks: NumPy scalars are numbers (bools are not).
    c = ControllerChoices(
        area_half_angle=np.float32(90.0),
        partition_half_angle=np.int64(45),
        drift=np.float32(0.5),
        min_other_swarm=np.int64(2),
        link_factor=np.float64(1.25),
    )
    assert (c.area_half_angle, c.partition_half_angle, c.drift) == (90.0, 45.0, 0.5)
    assert c.min_other_swarm == 2 and c.link_factor == 1.25
    assert type(c.area_half_angle) is float and type(c.partition_half_angle) is float
    assert type(c.drift) is float and type(c.min_other_swarm) is int
    pol = policy(drift=np.float32(0.5), min_other_swarm=np.int64(2))
    np.testing.assert_array_equal(
        pol.act(scene_rows()), policy(drift=0.5, min_other_swarm=2).act(scene_rows())
    )


def test_unset_partition_half_angle_follows_the_goal_area() -> None:
    assert (
        ControllerChoices(area_half_angle=80, partition_half_angle=None).partition_half_angle
        == 80.0
    )


def test_misspelt_choices_get_a_suggestion() -> None:
    with pytest.raises(ValueError, match=r"unknown key 'drfit' \(did you mean 'drift'\?\)"):
        policy(drfit=0.5)
    with pytest.raises(ValueError, match=r"isolated must be one of .* \(did you mean 'stay'\?\)"):
        policy(isolated="stya")
    with pytest.raises(ValueError, match=r"navigation .*'drift'\?"):
        policy(navigation="drfit")


def test_unknown_choice_and_bad_batch_raise() -> None:
    with pytest.raises(ValueError, match="LeeChongPolicy choices: unknown key 'colour'"):
        policy(colour="red")
    with pytest.raises(ValueError, match="env or params"):
        LeeChongPolicy()
    with pytest.raises(ValueError, match="env must be a swarm_env environment"):
        LeeChongPolicy(object())
    with pytest.raises(ValueError, match="shape"):
        policy().act(np.zeros((3, PARAMS.obs_dim + 1)))
    # The dict API names the agent whose observation does not fit with the others.
    rows = {"robot_0": np.zeros(PARAMS.obs_dim), "robot_1": np.zeros(PARAMS.obs_dim - 2)}
    with pytest.raises(ValueError, match=rf"robot_1 has shape \({PARAMS.obs_dim - 2},\)"):
        policy()(rows)
    with pytest.raises(ValueError, match="1-D array per agent"):
        policy()({"robot_0": np.zeros((1, PARAMS.obs_dim))})


@pytest.mark.parametrize(
    ("batch", "why"),
    [
        (np.zeros((2, PARAMS.obs_dim), dtype=complex), "dtype complex128"),
        (np.zeros((2, PARAMS.obs_dim), dtype=bool), "dtype bool"),
        (np.full((2, PARAMS.obs_dim), "1.0"), "dtype <U3"),
        (np.full((2, PARAMS.obs_dim), None), "NoneType"),  # an object array: what it holds
    ],
    ids=["complex", "bool", "str", "object"],
)
def test_observations_that_are_not_real_numbers_are_refused(batch: np.ndarray, why: str) -> None:
    # Not cast: a cast would drop an imaginary part, or read text as numbers, silently.
    with pytest.raises(ValueError, match=rf"batch must hold real numbers, got {why}$"):
        policy().act(batch)
    with pytest.raises(ValueError, match="batch must hold real numbers"):
        policy()({"robot_0": batch[0], "robot_1": batch[1]})


def test_frame_rotation_of_the_whole_observation_rotates_the_action() -> None:
    # The same world seen from frames turned by an arbitrary angle (not a multiple of the
    # ray spacing; no obstacles, so the lidar ring is unchanged).
    rng = np.random.default_rng(5)
    pts = rng.uniform(-3, 3, (14, 2))
    pol = policy()
    base = pol.act(make_obs(pts, goal=(0.2, 1.0))[None])[0]
    for angle in (0.4, 2.2, -1.3):
        turned = pol.act(make_obs(pts, goal=(0.2, 1.0), frame_angle=angle)[None])[0]
        np.testing.assert_allclose(rot(angle) @ turned, base, atol=1e-5)


def test_module_has_no_loop_state() -> None:
    # Acting twice on the same batch gives the same answer: no memory between steps.
    rows = scene_rows()
    pol = policy()
    np.testing.assert_array_equal(pol.act(rows), pol.act(rows))
    assert lc.BEHAVIORS[UNIFICATION] == "unification"
