"""Tests of swarm_env.metrics: known answers on hand-built swarms, an independent dense
reference on random swarms, and the symmetries every metric must have."""

from __future__ import annotations

import math
import tracemalloc
import warnings

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from swarm_env import metrics as m

SQ3 = math.sqrt(3.0)


# ---- builders ---------------------------------------------------------------------------------
def equilateral(d_u: float = 1.0) -> np.ndarray:
    return d_u * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, SQ3 / 2]])


def hexagon(d_u: float = 1.0) -> np.ndarray:
    """Centre (index 0) and the six vertices of a regular hexagon of side d_u."""
    angles = np.arange(6) * np.pi / 3
    ring = d_u * np.column_stack([np.cos(angles), np.sin(angles)])
    return np.vstack([[0.0, 0.0], ring])


def lattice(rows: int, cols: int, d_u: float = 1.0) -> np.ndarray:
    """A parallelogram patch of the triangular lattice of spacing d_u."""
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    x = i + 0.5 * j
    y = j * SQ3 / 2
    return d_u * np.column_stack([x.ravel(), y.ravel()]).astype(float)


def lattice_interior(rows: int, cols: int) -> np.ndarray:
    """Boolean mask of the patch's robots that are not on its boundary."""
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    inner = (i > 0) & (i < rows - 1) & (j > 0) & (j < cols - 1)
    return inner.ravel()


def random_swarm(n: int, seed: int, side: float | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    side = math.sqrt(n) * 1.1 if side is None else side  # about one robot per d_u²
    return rng.uniform(0.0, side, size=(n, 2))


def square(x0: float, y0: float, size: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size]])


# ---- dense references (independent of the module's cKDTree code) -----------------------------
def dense_d(pos: np.ndarray) -> np.ndarray:
    return cdist(pos, pos)


def dense_pairs(pos: np.ndarray, radius: float) -> set[tuple[int, int]]:
    d = dense_d(pos)
    i, j = np.nonzero(np.triu(d <= radius, k=1))
    return set(zip(i.tolist(), j.tolist(), strict=True))


def dense_neighbors_at_du(pos: np.ndarray, d_u: float, tol: float) -> np.ndarray:
    d = dense_d(pos)
    np.fill_diagonal(d, np.inf)
    return np.count_nonzero(np.abs(d - d_u) <= tol * d_u, axis=1)


def dense_triangle(pos: np.ndarray, sb: float, d_u: float, rule: str) -> np.ndarray:
    d = dense_d(pos)
    np.fill_diagonal(d, np.inf)
    d[d > sb] = np.inf
    order = np.argsort(d, axis=1)
    rows = np.arange(len(pos))
    s1, second = order[:, 0], order[:, 1]
    has_two = np.isfinite(d[rows, second])
    full = dense_d(pos)
    if rule == "nearest":
        s2 = second
    else:
        # s within SB of i; the leg s -> s1 is not limited by SB.
        cost = d + full[s1]  # dist(i, s) + dist(s, s1)
        cost[rows, s1] = np.inf
        s2 = np.argmin(cost, axis=1)
    err = (full[rows, s1] - d_u) ** 2 + (full[rows, s2] - d_u) ** 2 + (full[s1, s2] - d_u) ** 2
    return np.where(has_two, err, np.nan)


def dense_components(pos: np.ndarray, link: float) -> list[frozenset[int]]:
    """Components by repeated flooding on the dense adjacency (a different algorithm)."""
    adj = dense_d(pos) <= link
    unseen = set(range(len(pos)))
    groups = []
    while unseen:
        frontier = {unseen.pop()}
        group = set(frontier)
        while frontier:
            nxt = set(np.nonzero(adj[list(frontier)].any(axis=0))[0].tolist()) - group
            group |= nxt
            frontier = nxt
        unseen -= group
        groups.append(frozenset(group))
    return groups


def partition(labels: np.ndarray) -> set[frozenset[int]]:
    return {frozenset(np.flatnonzero(labels == k).tolist()) for k in np.unique(labels)}


# ---- neighbours at d_u ------------------------------------------------------------------------
def test_equilateral_triangle_has_zero_distance_matrix_error_and_lyapunov_terms() -> None:
    for d_u in (1.0, 2.5):
        pos = equilateral(d_u)
        sb = 3.5 * d_u
        np.testing.assert_allclose(m.triangle_errors(pos, sb, d_u), 0.0, atol=1e-12)
        assert m.distance_matrix_error(pos, sb, d_u) == pytest.approx(0.0, abs=1e-12)
        terms = m.lyapunov_terms(pos, sb, d_u)
        np.testing.assert_allclose(terms["d_i"], d_u / SQ3, rtol=1e-12)
        np.testing.assert_allclose(terms["alpha_deg"], 60.0, rtol=1e-12)
        for key in ("triangle_error", "f_l", "f_l_rad", "f_m"):
            np.testing.assert_allclose(terms[key], 0.0, atol=1e-12)


def test_lyapunov_terms_of_a_right_triangle_match_eq5_and_eq7_by_hand() -> None:
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    terms = m.lyapunov_terms(pos, 3.5, 1.0)
    # Robot 0: right angle; centroid (1/3, 1/3).
    d0 = math.sqrt(2.0) / 3.0
    tri = (math.sqrt(2.0) - 1.0) ** 2
    assert terms["alpha_deg"][0] == pytest.approx(90.0)
    assert terms["d_i"][0] == pytest.approx(d0)
    f_l = 0.5 * (d0 - 1 / SQ3) ** 2 + 0.5 * (60.0 - 90.0) ** 2
    assert terms["f_l"][0] == pytest.approx(f_l)
    f_l_rad = 0.5 * (d0 - 1 / SQ3) ** 2 + 0.5 * (math.pi / 3 - math.pi / 2) ** 2
    assert terms["f_l_rad"][0] == pytest.approx(f_l_rad)
    assert terms["triangle_error"][0] == pytest.approx(tri)
    assert terms["f_m"][0] == pytest.approx(tri + f_l)
    # Robot 1: 45° at p_1; centroid (1/3, 1/3), d = √5/3.
    assert terms["alpha_deg"][1] == pytest.approx(45.0)
    assert terms["d_i"][1] == pytest.approx(math.sqrt(5.0) / 3.0)
    # Every robot of one triangle has the same triangle error.
    np.testing.assert_allclose(m.triangle_errors(pos, 3.5), tri)


def test_hexagon_centre_has_six_neighbors_and_each_vertex_three() -> None:
    counts = m.neighbors_at_du(hexagon(), 1.0, 0.1)
    assert counts.dtype.kind == "i"
    assert counts.tolist() == [6, 3, 3, 3, 3, 3, 3]
    # Scale invariance of the definition: the same shape at d_u = 3.
    assert m.neighbors_at_du(hexagon(3.0), 3.0, 0.1).tolist() == [6, 3, 3, 3, 3, 3, 3]


def test_tolerance_boundary_counts_109_but_not_111() -> None:
    def count(distance: float, tol: float = 0.1) -> int:
        return int(m.neighbors_at_du(np.array([[0.0, 0.0], [distance, 0.0]]), 1.0, tol)[0])

    assert count(1.09) == 1
    assert count(1.11) == 0
    assert count(0.91) == 1
    assert count(0.89) == 0
    # Exactly on the boundary counts on both sides ("<="), despite 1.1 - 1 > 0.1 in floats.
    assert count(1.1) == 1
    assert count(0.9) == 1
    # A wider tolerance takes the far pair in.
    assert count(1.11, tol=0.2) == 1


def test_neighbor_histogram_clips_above_max_k_and_sums_to_n() -> None:
    counts = np.array([0, 1, 1, 6, 7, 9, 3])
    hist = m.neighbor_histogram(counts, max_k=6)
    assert hist.tolist() == [1, 2, 0, 1, 0, 0, 3]
    assert m.neighbor_histogram(counts, max_k=2).tolist() == [1, 2, 4]
    assert m.neighbor_histogram(np.zeros(0, dtype=int)).tolist() == [0] * 7
    with pytest.raises(ValueError):
        m.neighbor_histogram(np.array([1, -1]))
    with pytest.raises(ValueError):
        m.neighbor_histogram(np.array([1.5]))


def test_triangular_lattice_interior_has_six_neighbors_and_perfect_links() -> None:
    rows, cols = 9, 8
    pos = lattice(rows, cols)
    inner = lattice_interior(rows, cols)
    counts = m.neighbors_at_du(pos, 1.0, 0.1)
    assert np.all(counts[inner] == 6)
    assert counts[inner].mean() == 6.0
    assert np.all(counts[~inner] < 6)
    hist = m.neighbor_histogram(counts)
    assert hist[6] == inner.sum()
    assert hist.sum() == len(pos)
    assert m.link_length_error(pos, 1.0) == pytest.approx(0.0, abs=1e-12)
    assert m.n_components(pos, 0.5 * (1 + SQ3)) == 1


def test_shortest_path_rule_is_zero_on_a_perfect_lattice() -> None:
    pos = lattice(7, 7)
    errors = m.triangle_errors(pos, 3.5, 1.0, second_neighbor="shortest_path")
    np.testing.assert_allclose(errors, 0.0, atol=1e-12)
    # The "nearest" rule picks two of six tied robots, some 120° or 180° apart.
    nearest = m.triangle_errors(pos, 3.5, 1.0)
    assert np.all(np.isfinite(nearest))
    assert set(np.round(nearest, 6)) <= {0.0, round((SQ3 - 1) ** 2, 6), 1.0}


def test_second_neighbor_rules_choose_differently_where_they_should() -> None:
    # Robot 0 at the origin; s1 = (0.95, 0). The nearest other robot (-1, 0) lies behind;
    # (0.5, 0.9) is farther from robot 0 but closes the shorter path to s1.
    pos = np.array([[0.0, 0.0], [0.95, 0.0], [-1.0, 0.0], [0.5, 0.9]])
    d = cdist(pos, pos)
    near = m.triangle_errors(pos, 3.5, second_neighbor="nearest")[0]
    path = m.triangle_errors(pos, 3.5)[0]  # the default: the paper's shortest path
    assert near == pytest.approx((d[0, 1] - 1) ** 2 + (d[0, 2] - 1) ** 2 + (d[1, 2] - 1) ** 2)
    assert path == pytest.approx((d[0, 1] - 1) ** 2 + (d[0, 3] - 1) ** 2 + (d[1, 3] - 1) ** 2)
    with pytest.raises(ValueError):
        m.triangle_errors(pos, 3.5, second_neighbor="furthest")  # type: ignore[arg-type]


def test_shortest_path_finds_a_second_neighbor_beyond_the_first_k_queried() -> None:
    # Ten robots crowd behind robot 0; the best s2 is its 12th nearest robot.
    behind = np.column_stack([-1.05 - 0.01 * np.arange(10), 0.01 * np.arange(10)])
    pos = np.vstack([[0.0, 0.0], [1.0, 0.0], behind, [0.5, 1.3]])
    got = m.triangle_errors(pos, 3.5, second_neighbor="shortest_path")
    want = dense_triangle(pos, 3.5, 1.0, "shortest_path")
    np.testing.assert_allclose(got, want, rtol=1e-12)
    d = cdist(pos, pos)
    assert got[0] == pytest.approx((d[0, 1] - 1) ** 2 + (d[0, 12] - 1) ** 2 + (d[1, 12] - 1) ** 2)


# ---- robots without a triangle ----------------------------------------------------------------
def test_isolated_robots_have_nan_triangle_errors_and_are_excluded() -> None:
    # A perfect triangle, a robot 10 d_u away (nobody within SB) and a pair whose members
    # each see only one robot.
    pos = np.vstack([equilateral(), [[10.0, 0.0]], [[30.0, 0.0], [31.5, 0.0]]])
    errors = m.triangle_errors(pos, 3.5)
    np.testing.assert_allclose(errors[:3], 0.0, atol=1e-12)
    assert np.all(np.isnan(errors[3:]))
    assert m.distance_matrix_error(pos, 3.5) == pytest.approx(0.0, abs=1e-12)
    terms = m.lyapunov_terms(pos, 3.5)
    for key, values in terms.items():
        assert np.all(np.isnan(values[3:])), key
        assert np.all(np.isfinite(values[:3])), key


def test_sensing_radius_is_inclusive_for_the_triangle() -> None:
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [-3.5, 0.0]])
    assert np.isfinite(m.triangle_errors(pos, 3.5)[0])
    assert np.isnan(m.triangle_errors(pos, 3.49)[0])


def test_distance_matrix_error_is_nan_when_no_robot_has_two() -> None:
    for pos in (np.zeros((0, 2)), np.zeros((1, 2)), np.array([[0.0, 0], [1, 0]])):
        assert math.isnan(m.distance_matrix_error(pos, 3.5))
        assert np.all(np.isnan(m.triangle_errors(pos, 3.5)))
    spread = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    assert math.isnan(m.distance_matrix_error(spread, 3.5))


def test_coincident_robots_give_finite_values() -> None:
    pos = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    errors = m.triangle_errors(pos, 3.5)
    assert np.all(np.isfinite(errors))
    assert errors[0] == pytest.approx(3.0)  # three coincident: (0-1)² three times
    terms = m.lyapunov_terms(pos, 3.5)
    for values in terms.values():
        assert np.all(np.isfinite(values))
    assert m.min_pair_distance(pos) == 0.0


# ---- links and swarms -------------------------------------------------------------------------
def test_two_far_groups_are_two_components() -> None:
    pos = np.vstack([lattice(3, 3), lattice(3, 3) + np.array([20.0, 5.0])])
    link = 0.5 * (1 + SQ3)
    count, labels = m.swarm_labels(pos, link)
    assert count == 2
    assert m.n_components(pos, link) == 2
    assert partition(labels) == {frozenset(range(9)), frozenset(range(9, 18))}
    assert labels[0] == 0


def test_line_at_spacing_du_is_one_component_with_zero_link_error() -> None:
    pos = np.column_stack([np.arange(12) * 1.0, np.zeros(12)])
    assert m.n_components(pos, 0.5 * (1 + SQ3)) == 1
    assert m.link_length_error(pos, 1.0) == pytest.approx(0.0, abs=1e-12)
    # Stretch one gap past the link distance: two swarms.
    pos[6:, 0] += 1.0
    assert m.n_components(pos, 0.5 * (1 + SQ3)) == 2


def test_link_length_error_known_value_and_nan_without_links() -> None:
    pos = np.array([[0.0, 0.0], [1.2, 0.0], [10.0, 0.0], [10.9, 0.0]])
    # Links: 1.2 (error 0.2) and 0.9 (error 0.1); 1.2 < (1+√3)/2 ≈ 1.366.
    assert m.link_length_error(pos, 1.0) == pytest.approx(0.15)
    # With a shorter link bound only the 0.9 link is left.
    assert m.link_length_error(pos, 1.0, link_distance=1.0) == pytest.approx(0.1)
    assert math.isnan(m.link_length_error(np.array([[0.0, 0.0], [5.0, 0.0]]), 1.0))
    assert math.isnan(m.link_length_error(np.zeros((1, 2)), 1.0))


def test_single_robot_and_empty_swarm() -> None:
    one = np.array([[3.0, 4.0]])
    assert m.n_components(one, 1.0) == 1
    assert m.neighbors_at_du(one).tolist() == [0]
    assert m.min_pair_distance(one) == math.inf
    assert m.min_pair_distance(np.zeros((0, 2))) == math.inf
    assert m.n_components(np.zeros((0, 2)), 1.0) == 0
    i, j, d = m.pair_distances_within(one, 2.0)
    assert len(i) == len(j) == len(d) == 0
    s = m.summary(one, polygons=[square(5, 5, 1)], start_positions=one, goal_dir=(1, 0))
    assert s["n_components"] == 1
    assert s["neighbor_histogram"] == [1, 0, 0, 0, 0, 0, 0]
    assert math.isnan(s["distance_matrix_error"])
    assert s["goal_progress"] == 0.0


def test_split_merge_events() -> None:
    assert m.split_merge_events([1, 2, 2, 3, 1]) == (2, 2)
    assert m.split_merge_events([1, 4]) == (3, 0)
    assert m.split_merge_events([3, 3, 3]) == (0, 0)
    assert m.split_merge_events([5]) == (0, 0)
    assert m.split_merge_events([]) == (0, 0)
    assert m.split_merge_events(np.array([2, 1, 1, 3, 2, 4])) == (4, 2)


def test_min_pair_distance_known_value() -> None:
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.25], [10.0, 10.0]])
    assert m.min_pair_distance(pos) == pytest.approx(0.25)


# ---- motion, goal, obstacles ------------------------------------------------------------------
def test_order_parameter() -> None:
    same = np.array([[0.1, 0.0], [2.0, 0.0], [0.5, 0.0]])
    assert m.order_parameter(same) == pytest.approx(1.0)
    opposite = np.array([[1.0, 0.0], [-0.3, 0.0]])
    assert m.order_parameter(opposite) == pytest.approx(0.0, abs=1e-12)
    # Robots that did not move are left out, not counted as zero vectors.
    with_still = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    assert m.order_parameter(with_still) == pytest.approx(1.0)
    right_angle = np.array([[1.0, 0.0], [0.0, 5.0]])
    assert m.order_parameter(right_angle) == pytest.approx(math.sqrt(0.5))
    assert math.isnan(m.order_parameter(np.zeros((4, 2))))
    assert math.isnan(m.order_parameter(np.zeros((0, 2))))


def test_goal_progress_and_arrival_fraction() -> None:
    start = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, -1.0]])
    now = start + np.array([[3.0, 0.0], [1.0, 5.0], [-1.0, 0.0]])
    # G = +x, given unnormalised: progress is (3 + 1 - 1)/3 = 1.
    assert m.goal_progress(now, start, (2.0, 0.0)) == pytest.approx(1.0)
    assert m.goal_progress(now, start, (0.0, 1.0)) == pytest.approx(5.0 / 3.0)
    # now·x = [3, 2, 1]: past the line x = 2 are two of three.
    assert m.arrival_fraction(now, (1.0, 0.0), 2.0) == pytest.approx(2.0 / 3.0)
    assert m.arrival_fraction(now, (1.0, 0.0), 3.5) == 0.0
    assert m.arrival_fraction(now, (-1.0, 0.0), -3.0) == 1.0
    with pytest.raises(ValueError):
        m.goal_progress(now, start, (0.0, 0.0))
    with pytest.raises(ValueError):
        m.goal_progress(now, start[:2], (1.0, 0.0))


def test_obstacle_clearance_known_values() -> None:
    box = square(0.0, 0.0, 2.0)
    assert m.obstacle_clearance(np.array([[3.0, 1.0]]), [box]) == pytest.approx(1.0)  # edge
    assert m.obstacle_clearance(np.array([[5.0, 6.0]]), [box]) == pytest.approx(5.0)  # corner
    assert m.obstacle_clearance(np.array([[1.0, 1.0], [9.0, 9.0]]), [box]) == 0.0  # inside
    assert m.obstacle_clearance(np.array([[2.0, 0.5]]), [box]) == 0.0  # on the boundary
    assert m.obstacle_clearance(np.array([[1.0, 1.0]]), []) == math.inf
    # Closed ring given explicitly, clockwise, and a second polygon nearer.
    ring = np.vstack([box[::-1], box[-1:]])
    tri = np.array([[3.5, 0.0], [4.0, 0.0], [4.0, 2.0]])
    pts = np.array([[3.0, 1.0]])
    assert m.obstacle_clearance(pts, [ring, tri]) == pytest.approx(
        abs(0.5 * 1.0 - 2.0 * (3.0 - 3.5)) / math.hypot(0.5, 2.0)  # |edge × (p - a)| / |edge|
    )
    np.testing.assert_allclose(m.obstacle_distances(np.array([[1, 1], [3, 1]]), [box]), [0, 1])
    assert np.all(m.obstacle_distances(pts, []) == math.inf)


def test_concave_polygon_inside_and_notch() -> None:
    # A U shape: the notch (1..2 × 1..3) is outside the polygon.
    u = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], dtype=float)
    pts = np.array([[1.5, 2.5], [0.5, 2.0], [1.5, 0.5]])
    np.testing.assert_allclose(m.obstacle_distances(pts, [u]), [0.5, 0.0, 0.0])


def test_obstacle_clearance_culling_agrees_with_the_full_computation() -> None:
    shapely = pytest.importorskip("shapely")
    pos = random_swarm(6000, seed=3, side=80.0)
    polys = [
        square(10.0, 10.0, 5.0),
        np.array([[40.0, 40.0], [55.0, 42.0], [47.0, 60.0]]),
        square(70.0, -5.0, 3.0),
    ]
    per_robot = m.obstacle_distances(pos, polys)
    assert m.obstacle_clearance(pos, polys) == per_robot.min()
    # Against shapely as an independent reference.
    geoms = [shapely.Polygon(p) for p in polys]
    points = shapely.points(pos[:500])
    want = np.min([shapely.distance(g, points) for g in geoms], axis=0)
    np.testing.assert_allclose(per_robot[:500], want, atol=1e-12)


def test_obstacle_distances_are_exact_on_axis_aligned_squares() -> None:
    # Every answer here is a small binary fraction (edges) or a 3-4-5 hypotenuse (corners),
    # so a correct distance has no rounding at all: equality, not approx.
    boxes = [square(0.0, 0.0, 2.0), square(10.0, -4.0, 0.5)]
    cases = [
        ((3.0, 1.0), 1.0),  # right of the first box's edge
        ((-0.25, 1.5), 0.25),  # left of it
        ((1.0, 2.125), 0.125),  # above it
        ((5.0, 6.0), 5.0),  # off its corner (2, 2): 3-4-5
        ((-3.0, -4.0), 5.0),  # off its corner (0, 0)
        ((13.5, -3.75), 3.0),  # the second box's edge x = 10.5 is nearer than the first's
        ((10.25, -3.75), 0.0),  # inside the second
        ((1.0, 1.0), 0.0),  # inside the first
        ((2.0, 0.5), 0.0),  # on an edge
        ((2.0, 2.0), 0.0),  # on a vertex
    ]
    pos = np.array([p for p, _ in cases])
    want = np.array([d for _, d in cases])
    for polys in (boxes, [np.vstack([b[::-1], b[:1]]) for b in boxes]):  # CCW; CW closed
        got = m.obstacle_distances(pos, polys)
        assert np.array_equal(got, want), got
        for k in range(len(pos)):
            assert m.obstacle_clearance(pos[k : k + 1], polys) == want[k]


def _exact_distance(p: tuple[float, float], polygon: np.ndarray) -> float:
    """Distance from p to a simple polygon in exact rational arithmetic, rounded once."""
    from fractions import Fraction as F

    px, py = F(p[0]), F(p[1])
    v = [(F(x), F(y)) for x, y in polygon.tolist()]
    best: F | None = None
    inside = False
    for (ax, ay), (bx, by) in zip(v, v[1:] + v[:1]):
        ex, ey = bx - ax, by - ay
        t = min(max(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), F(0)), F(1))
        d2 = (ax + t * ex - px) ** 2 + (ay + t * ey - py) ** 2
        best = d2 if best is None else min(best, d2)
        if (ay > py) != (by > py) and px < ax + (py - ay) * ex / ey:
            inside = not inside
    assert best is not None
    return 0.0 if inside or best == 0 else math.sqrt(float(best))


def test_obstacle_distances_match_an_exact_rational_reference() -> None:
    # Slanted edges, a concave notch and awkward decimals. The reference is exact up to one
    # rounding of d² and one of the square root; a float computation also rounds differences
    # of coordinates (|x| <= 10 here), hence a budget of a few ulps of the distance plus a
    # few ulps of the coordinates.
    polys = [
        np.array([[0.1, 0.2], [3.7, 0.9], [2.3, 4.1]]),
        np.array([[5.0, 0.0], [8.0, 0.0], [8.0, 3.0], [7.0, 3.0], [6.5, 1.0], [6.0, 3.0]]),
    ]
    pos = random_swarm(300, seed=11, side=10.0) - 1.0
    got = m.obstacle_distances(pos, polys)
    want = np.array([min(_exact_distance(tuple(q), poly) for poly in polys) for q in pos])
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)
    assert m.obstacle_clearance(pos, polys) == got.min()


def test_degenerate_polygons_are_the_point_or_segment_they_reduce_to() -> None:
    pos = np.array([[3.0, 4.0], [1.0, -2.0]])
    point = np.array([[0.0, 0.0]])
    segment = np.array([[0.0, 0.0], [2.0, 0.0]])
    flat = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # three collinear vertices
    np.testing.assert_array_equal(m.obstacle_distances(pos, [point]), [5.0, math.sqrt(5.0)])
    np.testing.assert_array_equal(m.obstacle_distances(pos, [segment]), [math.hypot(1, 4), 2])
    np.testing.assert_array_equal(m.obstacle_distances(pos, [flat]), [math.hypot(1, 4), 2])
    assert m.obstacle_clearance(pos, [point, segment]) == 2.0


@pytest.mark.parametrize("offset", [0.0, 1e6, -3e9])
def test_clearance_culling_equals_the_full_minimum_far_from_the_origin(offset: float) -> None:
    # The box bounds and the distances round at the coordinates' scale; the cull's margin
    # must keep every pair that could tie the minimum.
    pos = random_swarm(2000, seed=5, side=40.0) + offset
    polys = [square(offset + 10.0, offset + 10.0, 3.0), square(offset + 41.0, offset, 2.0)]
    assert m.obstacle_clearance(pos, polys) == m.obstacle_distances(pos, polys).min()


# ---- tree path == dense reference ---------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_cKDTree_paths_agree_with_a_dense_reference_on_500_robots(seed: int) -> None:
    pos = random_swarm(500, seed)
    d_u, tol, sb, link = 1.0, 0.1, 3.5, 0.5 * (1 + SQ3)

    i, j, dist = m.pair_distances_within(pos, sb)
    assert np.all(i < j)
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == dense_pairs(pos, sb)
    np.testing.assert_allclose(dist, np.linalg.norm(pos[i] - pos[j], axis=1), rtol=1e-14)
    order = np.lexsort((j, i))
    assert np.array_equal(order, np.arange(len(i)))

    np.testing.assert_array_equal(
        m.neighbors_at_du(pos, d_u, tol), dense_neighbors_at_du(pos, d_u, tol)
    )
    for rule in ("nearest", "shortest_path"):
        got = m.triangle_errors(pos, sb, d_u, second_neighbor=rule)
        want = dense_triangle(pos, sb, d_u, rule)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, rtol=1e-10, equal_nan=True)
    # A small SB leaves some robots without a triangle: the NaNs must agree too.
    got = m.triangle_errors(pos, 0.6, d_u)
    want = dense_triangle(pos, 0.6, d_u, "shortest_path")
    assert np.isnan(want).any() and not np.isnan(want).all()
    np.testing.assert_allclose(got, want, rtol=1e-10, equal_nan=True)
    assert m.distance_matrix_error(pos, 0.6, d_u) == pytest.approx(np.nanmean(want))

    count, labels = m.swarm_labels(pos, link)
    reference = dense_components(pos, link)
    assert count == len(reference) > 1
    assert partition(labels) == set(reference)

    d = dense_d(pos)
    np.fill_diagonal(d, np.inf)
    assert m.min_pair_distance(pos) == pytest.approx(d.min(), rel=1e-14)
    links = d[np.triu_indices(len(pos), 1)]
    links = links[links <= link]
    assert m.link_length_error(pos, d_u) == pytest.approx(np.mean(np.abs(links - d_u)))


# ---- symmetries ---------------------------------------------------------------------------------
PER_ROBOT = ("neighbors_at_du", "triangle_errors", "shortest_path", "obstacle_distances")


def per_robot_outputs(pos: np.ndarray, polys: list[np.ndarray]) -> dict[str, np.ndarray]:
    out = {
        "neighbors_at_du": m.neighbors_at_du(pos, 1.0, 0.1).astype(float),
        "triangle_errors": m.triangle_errors(pos, 3.5),
        "shortest_path": m.triangle_errors(pos, 3.5, second_neighbor="shortest_path"),
        "obstacle_distances": m.obstacle_distances(pos, polys),
    }
    out.update({f"lyapunov_{k}": v for k, v in m.lyapunov_terms(pos, 3.5).items()})
    return out


def test_permuting_robots_permutes_per_robot_outputs() -> None:
    pos = random_swarm(300, seed=5)
    pos = np.vstack([pos, [[500.0, 500.0]]])  # one isolated robot, NaN triangle
    polys = [square(4.0, 4.0, 2.0)]
    perm = np.random.default_rng(9).permutation(len(pos))
    before = per_robot_outputs(pos, polys)
    after = per_robot_outputs(pos[perm], polys)
    for key in before:
        np.testing.assert_allclose(after[key], before[key][perm], rtol=1e-12, equal_nan=True)
    _, labels = m.swarm_labels(pos, 1.366)
    _, labels_perm = m.swarm_labels(pos[perm], 1.366)
    # New robot k is old robot perm[k]: map the new groups back to old indices.
    mapped = {frozenset(perm[sorted(g)].tolist()) for g in partition(labels_perm)}
    assert mapped == partition(labels)


def scalar_metrics(
    pos: np.ndarray,
    start: np.ndarray,
    polys: list[np.ndarray],
    goal_dir: np.ndarray,
    goal_offset: float,
) -> dict[str, float]:
    s = m.summary(
        pos,
        d_u=1.0,
        sensing_radius=3.5,
        tolerance=0.1,
        link_distance=0.5 * (1 + SQ3),
        polygons=polys,
        start_positions=start,
        goal_dir=goal_dir,
        goal_offset=goal_offset,
    )
    out = {k: float(v) for k, v in s.items() if not isinstance(v, list)}
    out.update({f"hist{k}": float(v) for k, v in enumerate(s["neighbor_histogram"])})
    terms = m.lyapunov_terms(pos, 3.5)
    out.update({f"mean_{k}": float(np.nanmean(v)) for k, v in terms.items()})
    out["dme_shortest_path"] = m.distance_matrix_error(pos, 3.5, second_neighbor="shortest_path")
    out["order_parameter"] = m.order_parameter(pos - start)
    return out


def test_scalar_metrics_are_invariant_to_translation_and_rotation() -> None:
    rng = np.random.default_rng(11)
    start = random_swarm(400, seed=12)
    pos = start + rng.normal(0.0, 0.3, size=start.shape) + [2.0, 0.5]
    polys = [square(3.0, 3.0, 2.0), np.array([[10.0, 12.0], [14.0, 11.0], [12.0, 16.0]])]
    goal = np.array([1.0, 0.0])
    offset = 15.0
    base = scalar_metrics(pos, start, polys, goal, offset)
    assert 0 < base["arrival_fraction"] < 1 and base["n_components"] > 1
    for theta, shift in ((0.0, (123.4, -56.7)), (0.7, (0.0, 0.0)), (2.9, (-1e3, 2e3))):
        rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        t = np.asarray(shift)

        def move(x: np.ndarray, rot: np.ndarray = rot, t: np.ndarray = t) -> np.ndarray:
            return x @ rot.T + t

        g2 = rot @ goal
        moved = scalar_metrics(
            move(pos), move(start), [move(p) for p in polys], g2, offset + float(t @ g2)
        )
        assert moved.keys() == base.keys()
        for key, value in base.items():
            assert moved[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key


def test_summary_has_every_key_and_json_friendly_types() -> None:
    pos = lattice(5, 5)
    s = m.summary(
        pos,
        d_u=1.0,
        sensing_radius=3.5,
        tolerance=0.1,
        link_distance=1.366,
        polygons=[square(-5.0, 0.0, 1.0)],
        start_positions=pos - [0.5, 0.0],
        goal_dir=(1.0, 0.0),
        goal_offset=2.0,
    )
    expected = {
        "n_robots",
        "neighbors_at_du",
        "neighbor_histogram",
        "mean_neighbors_at_du",
        "six_neighbors",
        "hexatic_order",
        "psi6_local",
        "psi6_six_nearest",
        "psi6_global",
        "distance_matrix_error",
        "link_length_error",
        "n_components",
        "largest_swarm_aspect_ratio",
        "min_pair_distance",
        "close_pairs",
        "min_obstacle_clearance",
        "goal_progress",
        "arrival_fraction",
        "deviation_energy",
        "relative_connectivity",
        "cohesion_radius",
    }
    assert set(s) == expected
    assert s["neighbors_at_du"] == m.neighbors_at_du(pos).tolist()
    assert all(type(v) is int for v in s["neighbors_at_du"])
    assert sum(s["neighbor_histogram"]) == 25
    assert type(s["n_components"]) is int and s["n_components"] == 1
    assert s["link_length_error"] == pytest.approx(0.0, abs=1e-12)
    assert s["min_pair_distance"] == pytest.approx(1.0)
    assert s["min_obstacle_clearance"] == pytest.approx(4.0)
    assert s["goal_progress"] == pytest.approx(0.5)
    assert s["mean_neighbors_at_du"] == pytest.approx(np.mean(s["neighbors_at_du"]))
    for key in expected - {"neighbors_at_du", "neighbor_histogram"}:
        assert isinstance(s[key], (int, float)), key
    # Without goal inputs the goal metrics are NaN, not errors.
    bare = m.summary(pos)
    assert math.isnan(bare["goal_progress"]) and math.isnan(bare["arrival_fraction"])
    assert bare["min_obstacle_clearance"] == math.inf


def test_ten_thousand_robots_without_a_dense_matrix() -> None:
    pos = lattice(100, 100) + np.random.default_rng(0).normal(0.0, 0.02, size=(10_000, 2))
    tracemalloc.start()
    try:
        s = m.summary(
            pos,
            polygons=[square(30.0, 30.0, 5.0)],
            start_positions=pos,
            goal_dir=(1.0, 0.0),
            goal_offset=50.0,
        )
        path = m.distance_matrix_error(pos, 3.5, second_neighbor="shortest_path")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # A dense 10,000 × 10,000 float matrix alone would be 800 MB.
    assert peak < 200e6
    assert s["n_robots"] == 10_000
    assert s["n_components"] == 1
    assert s["mean_neighbors_at_du"] > 5.0
    assert s["min_obstacle_clearance"] == 0.0
    assert 0.0 <= path < 0.05


def test_invalid_inputs_raise() -> None:
    with pytest.raises(ValueError):
        m.neighbors_at_du(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        m.neighbors_at_du(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError):
        m.neighbors_at_du(np.zeros((2, 2)), d_u=0.0)
    with pytest.raises(ValueError):
        m.neighbors_at_du(np.zeros((2, 2)), tolerance=-0.1)
    with pytest.raises(ValueError):
        m.pair_distances_within(np.zeros((2, 2)), -1.0)
    with pytest.raises(ValueError, match=r"each polygon must have shape \(N, 2\)"):
        m.obstacle_clearance(np.zeros((2, 2)), [np.zeros((3, 3))])
    with pytest.raises(ValueError, match="each polygon must have at least one vertex"):
        m.obstacle_distances(np.zeros((2, 2)), [np.zeros((0, 2))])
    with pytest.raises(ValueError, match="each polygon must be finite"):
        m.obstacle_clearance(np.zeros((2, 2)), [np.array([[0, 0], [1, 0], [0, np.nan]])])


def test_two_nearest_reading_cannot_score_a_perfect_lattice_zero() -> None:
    # The reason the Distance-Matrix triangle uses the paper's shortest-path s2 (docs/
    # environment.md): with six robots tied at d_u, "the two nearest" may lie 120° or 180°
    # apart, so a perfect lattice scores well above 0 under that reading.
    ii, jj = np.meshgrid(np.arange(30), np.arange(30))
    lattice = np.column_stack([ii.ravel() + 0.5 * (jj.ravel() % 2), jj.ravel() * SQ3 / 2])
    nearest = m.triangle_errors(lattice, 3.5, second_neighbor="nearest")
    assert np.nanmean(nearest) > 0.05
    assert m.distance_matrix_error(lattice, 3.5) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("scale", [1e151, 1e200, 1e300])
def test_coordinates_too_large_to_square_are_refused_with_one_line(scale: float) -> None:
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]]) * scale
    with pytest.raises(ValueError, match=r"positions must lie within ±1e\+150"):
        m.summary(pos)
    with pytest.raises(ValueError, match=r"d_u must be a finite number > 0 and <= 1e\+150"):
        m.summary(pos / scale, d_u=scale)
    # Just inside: finite, no scipy overflow.
    edge = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]]) * 1e149
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = m.summary(edge, d_u=1e149)
    assert math.isfinite(out["distance_matrix_error"]) and out["n_components"] == 1


def test_complex_positions_are_refused_not_truncated() -> None:
    with pytest.raises(ValueError, match="real numbers"):
        m.summary(np.array([[0.0, 1j], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="real numbers"):
        m.obstacle_distances(np.zeros((1, 2)), [np.array([[0, 0], [1, 0], [0, 1j]])])
