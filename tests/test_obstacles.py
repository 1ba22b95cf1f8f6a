"""Tests of swarm_env.obstacles: known answers on hand-built shapes, shapely references, fuzz."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import shapely

from swarm_env.obstacles import Obstacle, ObstacleField, Patrol, _segment_min_rows

# Unit square at x in [2, 3], centred on the x axis.
SQUARE = Obstacle.rectangle(2.0, 3.0, -0.5, 0.5)
# L-shape: [0, 2] x [0, 2] without the top-right quadrant (1, 2] x (1, 2].
L_SHAPE = Obstacle(
    np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])
)


def star(center: tuple[float, float], r_out: float, r_in: float, n: int = 5) -> Obstacle:
    """A concave star polygon."""
    angles = np.pi / 2 + np.pi * np.arange(2 * n) / n
    radii = np.where(np.arange(2 * n) % 2 == 0, r_out, r_in)
    ring = np.asarray(center) + radii[:, None] * np.column_stack((np.cos(angles), np.sin(angles)))
    return Obstacle(ring)


def regular_polygon(
    center: tuple[float, float], radius: float, n: int, rotation: float
) -> Obstacle:
    """A regular n-gon of circumradius ``radius``, first vertex at angle ``rotation``."""
    angles = rotation + 2.0 * np.pi * np.arange(n) / n
    return Obstacle(np.asarray(center) + radius * np.column_stack((np.cos(angles), np.sin(angles))))


def mixed_obstacles() -> list[Obstacle]:
    """Convex and concave polygons spread over [-6, 6]^2."""
    return [
        Obstacle.rectangle(-5.0, -3.0, -5.0, -2.0),
        Obstacle(L_SHAPE.vertices + np.array([2.0, -5.0])),
        star((0.0, 3.0), 2.0, 0.8),
        regular_polygon((-4.0, 3.0), 1.2, 7, rotation=0.2),
        Obstacle(np.array([[3.0, 1.0], [5.5, 2.0], [4.0, 2.2], [5.0, 4.5], [3.2, 3.0]])),
    ]


def union(field: ObstacleField) -> shapely.Geometry:
    return shapely.union_all([shapely.Polygon(p) for p in field.polygons])


def ray_directions(n_rays: int) -> np.ndarray:
    angles = 2 * np.pi * np.arange(n_rays) / n_rays
    return np.column_stack((np.cos(angles), np.sin(angles)))


# ---- Patrol ------------------------------------------------------------------------------
def test_patrol_offsets_follow_a_triangle_wave() -> None:
    patrol = Patrol(start=(1.0, 0.0), end=(1.0, 4.0), speed=0.5)  # period 16 steps
    assert patrol.length == pytest.approx(4.0)
    np.testing.assert_allclose(patrol.offset(0), [1.0, 0.0])
    np.testing.assert_allclose(patrol.offset(4), [1.0, 2.0])  # quarter period: midway out
    np.testing.assert_allclose(patrol.offset(8), [1.0, 4.0])  # half period: at the end
    np.testing.assert_allclose(patrol.offset(12), [1.0, 2.0])  # three quarters: midway back
    np.testing.assert_allclose(patrol.offset(16), [1.0, 0.0], atol=1e-12)  # full period
    np.testing.assert_allclose(patrol.offset(16 + 3), patrol.offset(3))  # periodic


def test_patrol_with_equal_ends_stays_put_and_bad_values_raise() -> None:
    np.testing.assert_allclose(Patrol((2.0, 3.0), (2.0, 3.0), 1.0).offset(17), [2.0, 3.0])
    with pytest.raises(ValueError, match="speed"):
        Patrol((0.0, 0.0), (1.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="speed"):
        Patrol((0.0, 0.0), (1.0, 0.0), float("nan"))
    with pytest.raises(ValueError, match="start"):
        Patrol((0.0, 0.0, 0.0), (1.0, 0.0), 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="end"):
        Patrol((0.0, 0.0), (float("inf"), 0.0), 1.0)


# ---- Obstacle validation -----------------------------------------------------------------
def test_clockwise_input_is_reoriented_counter_clockwise() -> None:
    clockwise = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    obstacle = Obstacle(clockwise)
    assert shapely.Polygon(obstacle.vertices).exterior.is_ccw
    assert {tuple(v) for v in obstacle.vertices} == {tuple(v) for v in clockwise}
    # The kernels rely on the orientation: a clockwise input must give the same answers.
    ccw_field = ObstacleField([Obstacle(clockwise[::-1].copy())])
    cw_field = ObstacleField([obstacle])
    origins = np.array([[-1.0, 0.5], [0.5, 2.0]])
    dirs = ray_directions(8)
    np.testing.assert_allclose(
        cw_field.lidar(origins, dirs, 3.0), ccw_field.lidar(origins, dirs, 3.0)
    )
    end, hit = cw_field.cut_motion([[-0.5, 0.5]], [[0.5, 0.5]], 0.1)
    np.testing.assert_allclose(end, [[-0.1, 0.5]])
    assert hit.all()


def test_closing_vertex_is_dropped_and_vertices_are_read_only() -> None:
    closed = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    obstacle = Obstacle(closed)
    assert obstacle.vertices.shape == (3, 2)
    with pytest.raises(ValueError):
        obstacle.vertices[0, 0] = 5.0


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        (np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]), "simple"),  # bow tie
        (np.array([[0.0, 0.0], [1.0, 0.0]]), "at least 3"),
        (np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]), "at least 3"),
        (np.array([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]]), "finite"),
        (np.zeros((4, 3)), "shape"),
        (np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), "area|simple"),  # collinear
    ],
)
def test_invalid_polygons_raise_value_error(vertices: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Obstacle(vertices)


def test_motion_must_be_a_patrol() -> None:
    with pytest.raises(ValueError, match="Patrol"):
        Obstacle(SQUARE.vertices, motion=(1.0, 2.0))  # type: ignore[arg-type]


def test_obstacle_equality_hash_and_moving_vertices() -> None:
    patrol = Patrol((0.0, 0.0), (2.0, 0.0), 0.5)
    moving = Obstacle(SQUARE.vertices, patrol)
    assert Obstacle.rectangle(2.0, 3.0, -0.5, 0.5) == SQUARE
    assert hash(Obstacle.rectangle(2.0, 3.0, -0.5, 0.5)) == hash(SQUARE)
    assert moving != SQUARE
    assert moving.moving
    assert not SQUARE.moving
    assert len({SQUARE, Obstacle.rectangle(2.0, 3.0, -0.5, 0.5), moving}) == 2
    field = ObstacleField([moving, SQUARE])
    field.update(4)
    np.testing.assert_allclose(field.polygons[0], SQUARE.vertices + np.array([2.0, 0.0]))
    np.testing.assert_array_equal(field.polygons[1], SQUARE.vertices)


def test_obstacle_pickle_and_deepcopy_round_trip() -> None:
    moving = Obstacle(L_SHAPE.vertices, Patrol((0.0, 1.0), (3.0, 1.0), 0.25))
    for clone in (pickle.loads(pickle.dumps(moving)), copy.deepcopy(moving)):
        assert clone == moving
        assert clone is not moving
        assert not clone.vertices.flags.writeable
        np.testing.assert_array_equal(clone.vertices, moving.vertices)
        assert clone.motion == moving.motion


# ---- contains ----------------------------------------------------------------------------
def test_contains_convex_square_excludes_boundary() -> None:
    field = ObstacleField([SQUARE])
    points = np.array(
        [[2.5, 0.0], [2.01, 0.49], [1.99, 0.0], [2.0, 0.0], [3.0, 0.2], [2.5, 0.5], [2.0, 0.5]]
    )
    np.testing.assert_array_equal(
        field.contains(points), [True, True, False, False, False, False, False]
    )


def test_contains_concave_l_shape() -> None:
    field = ObstacleField([L_SHAPE])
    points = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5], [1.0, 1.5], [-0.1, 0.5]])
    # The notch (1.5, 1.5) is outside; (1.0, 1.5) is on the inner boundary.
    np.testing.assert_array_equal(field.contains(points), [True, True, True, False, False, False])


def test_contains_matches_shapely_on_random_points() -> None:
    rng = np.random.default_rng(1)
    field = ObstacleField(mixed_obstacles())
    points = rng.uniform(-6.0, 6.0, (4000, 2))
    expected = shapely.contains_xy(union(field), points[:, 0], points[:, 1])
    np.testing.assert_array_equal(field.contains(points), expected)
    assert 200 < expected.sum() < 3800  # the sample really tests both answers


# ---- lidar -------------------------------------------------------------------------------
def test_lidar_known_answers() -> None:
    field = ObstacleField([SQUARE, Obstacle.rectangle(50.0, 51.0, -0.5, 0.5)])
    dirs = np.array([[[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]])
    ranges = field.lidar(np.array([[0.0, 0.0]]), dirs, 5.0)
    # +x hits the square's near side at 2; +y misses; -x meets nothing within range.
    np.testing.assert_allclose(ranges, [[2.0, 5.0, 5.0]])
    # The far square (50 units away) is beyond the range: max_range.
    far = field.lidar(np.array([[45.0, 0.0]]), np.array([[[1.0, 0.0]]]), 4.0)
    np.testing.assert_allclose(far, [[4.0]])
    assert field.lidar(np.array([[45.0, 0.0]]), np.array([[[1.0, 0.0]]]), 6.0)[0, 0] == (
        pytest.approx(5.0)
    )


def test_lidar_per_robot_rows_and_shared_directions() -> None:
    field = ObstacleField([SQUARE])
    origins = np.array([[0.0, 0.0], [10.0, 10.0], [2.5, -2.0], [4.0, 0.25]])
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    expected = np.array(
        [
            [2.0, 3.0, 3.0, 3.0],
            [3.0, 3.0, 3.0, 3.0],
            [3.0, 1.5, 3.0, 3.0],
            [3.0, 3.0, 1.0, 3.0],
        ]
    )
    np.testing.assert_allclose(field.lidar(origins, dirs, 3.0), expected)
    per_robot = np.broadcast_to(dirs, (4, 4, 2))
    np.testing.assert_allclose(field.lidar(origins, per_robot, 3.0), expected)
    # Robot order must not matter.
    np.testing.assert_allclose(field.lidar(origins[::-1], dirs, 3.0), expected[::-1])


def test_lidar_ray_through_a_vertex_is_seen() -> None:
    field = ObstacleField([Obstacle.rectangle(2.0, 3.0, 0.0, 1.0)])
    diagonal = np.array([1.0, 1.0]) / np.sqrt(2.0)
    ranges = field.lidar(
        np.array([[0.0, 0.0], [1.0, -1.0]]), np.array([[[1.0, 0.0]], [diagonal]]), 5.0
    )
    np.testing.assert_allclose(ranges, [[2.0], [np.sqrt(2.0)]])


def test_lidar_matches_shapely_on_random_rays() -> None:
    rng = np.random.default_rng(2)
    field = ObstacleField(mixed_obstacles())
    max_range = 3.5
    origins = rng.uniform(-7.0, 7.0, (600, 2))
    origins = origins[~field.contains(origins)][:300]
    angles = rng.uniform(0.0, 2 * np.pi, (len(origins), 12))
    dirs = np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    ranges = field.lidar(origins, dirs, max_range)

    boundary = union(field).boundary
    starts = np.repeat(origins, 12, axis=0)
    ends = starts + max_range * dirs.reshape(-1, 2)
    rays = shapely.linestrings(np.stack((starts, ends), axis=1))
    hits = shapely.intersection(rays, boundary)
    expected = np.where(
        shapely.is_empty(hits), max_range, shapely.distance(shapely.points(starts), hits)
    ).reshape(ranges.shape)
    np.testing.assert_allclose(ranges, expected, atol=1e-9)
    assert (expected < max_range).mean() > 0.2  # enough rays actually hit something


@pytest.mark.parametrize(("n_groups", "longest"), [(10, 3), (600, 4), (600, 12)])
def test_segment_min_rows_matches_a_loop_in_both_regimes(n_groups: int, longest: int) -> None:
    # Few runs or long runs use reduceat, many short runs the row-folding loop.
    rng = np.random.default_rng(6)
    ids = np.sort(rng.choice(3 * n_groups, n_groups, replace=False))
    sizes = rng.integers(1, longest + 1, n_groups)
    sizes[0] = longest
    sorted_ids = np.repeat(ids, sizes)
    values = rng.normal(size=(len(sorted_ids), 5))
    starts, minima = _segment_min_rows(values, sorted_ids)
    np.testing.assert_array_equal(sorted_ids[starts], ids)
    expected = np.array([values[sorted_ids == i].min(axis=0) for i in ids])
    np.testing.assert_array_equal(minima, expected)


@pytest.mark.parametrize("n_robots", [5, 60, 700])
def test_lidar_dense_and_sparse_paths_give_the_same_bits(
    n_robots: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Small inputs take dense shortcuts (pair listing, per-robot minimum); forcing the
    # sparse paths must change nothing, with shared and per-robot ray directions alike.
    from swarm_env import obstacles

    rng = np.random.default_rng(n_robots)
    field = ObstacleField(mixed_obstacles())
    origins = rng.uniform(-7.0, 7.0, (2 * n_robots, 2))
    origins = origins[~field.contains(origins)][:n_robots]
    shared = ray_directions(16)
    angles = rng.uniform(0.0, 2 * np.pi, (len(origins), 9))
    per_robot = np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    dense = [field.lidar(origins, d, 3.0) for d in (shared, per_robot)]
    monkeypatch.setattr(obstacles, "_DENSE_PAIRS", 0)
    monkeypatch.setattr(obstacles, "_DENSE_STACK", 0)
    sparse = [ObstacleField(mixed_obstacles()).lidar(origins, d, 3.0) for d in (shared, per_robot)]
    for a, b in zip(dense, sparse, strict=True):
        np.testing.assert_array_equal(a, b)
    assert (dense[0] < 3.0).any()  # some rays hit, so the minimum was exercised


def test_cached_boxes_and_ray_tables_follow_the_obstacles_and_the_rays() -> None:
    # The field caches grown boxes and ray-edge products; moving an obstacle or changing
    # the rays must give what a fresh field gives.
    patrol = Patrol(start=(0.0, 0.0), end=(0.0, 4.0), speed=0.5)
    make = lambda: ObstacleField(  # noqa: E731
        [Obstacle.rectangle(-0.5, 0.5, 2.0, 3.0, motion=patrol), SQUARE]
    )
    field = make()
    # The last robot is clear of the obstacle's first position and not of its later ones.
    origins = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [4.0, 0.2], [0.0, 4.2]])
    for t in (0, 3, 5, 16):
        fresh = make()
        field.update(t)
        fresh.update(t)
        for n_rays in (8, 5):
            dirs = ray_directions(n_rays)
            for max_range in (4.0, 0.5):
                np.testing.assert_array_equal(
                    field.lidar(origins, dirs, max_range), fresh.lidar(origins, dirs, max_range)
                )
        step = np.array([[0.0, 3.0], [0.0, 3.0], [1.5, 0.0], [-2.0, 0.0], [0.0, 0.6]])
        for got, want in zip(
            field.cut_motion(origins, origins + step, 0.01),
            fresh.cut_motion(origins, origins + step, 0.01),
            strict=True,
        ):
            np.testing.assert_array_equal(got, want)
    up = np.array([[0.0, 1.0]])
    field.update(5)  # offset (0, 2.5): the moving box spans y in [4.5, 5.5]
    assert field.lidar(origins[-1:], up, 0.5)[0, 0] == pytest.approx(0.3)
    assert field.cut_motion(origins[-1:], origins[-1:] + np.array([0.0, 0.6]), 0.01)[1].all()


# ---- cut_motion --------------------------------------------------------------------------
def test_cut_motion_stops_margin_before_a_wall() -> None:
    field = ObstacleField([SQUARE])
    start = np.array([[0.0, 0.0], [1.0, 0.6], [1.0, 0.0], [1.5, 0.0], [4.0, 0.0], [1.99, 0.0]])
    end = np.array([[2.5, 0.0], [4.0, 0.6], [1.999, 0.0], [4.0, 0.0], [5.0, 1.0], [2.2, 0.0]])
    new_end, hit = field.cut_motion(start, end, 0.01)
    expected = end.copy()
    expected[0] = [1.99, 0.0]  # through the near wall: margin before x = 2
    expected[3] = [1.99, 0.0]  # through the whole square: before the first crossing
    expected[5] = [1.99, 0.0]  # already at the margin: stays, never behind the start
    # [1] parallel above the square and [2] stopping short of it are untouched;
    # [4] moves away from the far side.
    np.testing.assert_allclose(new_end, expected, atol=1e-12)
    np.testing.assert_array_equal(hit, [True, False, False, True, False, True])


def test_cut_motion_never_goes_behind_the_start() -> None:
    field = ObstacleField([SQUARE])
    # The wall is 0.005 ahead but the margin is 0.05: the robot stays where it is.
    new_end, hit = field.cut_motion([[1.995, 0.0]], [[2.1, 0.0]], 0.05)
    np.testing.assert_allclose(new_end, [[1.995, 0.0]])
    assert hit.all()


def test_cut_motion_through_a_vertex_and_zero_moves() -> None:
    field = ObstacleField([Obstacle.rectangle(0.0, 1.0, 0.0, 1.0)])
    start = np.array([[-1.0, -1.0], [-1.0, -1.0]])
    end = np.array([[0.5, 0.5], [-1.0, -1.0]])
    new_end, hit = field.cut_motion(start, end, 0.0)
    np.testing.assert_allclose(new_end, [[0.0, 0.0], [-1.0, -1.0]], atol=1e-12)
    np.testing.assert_array_equal(hit, [True, False])


def test_cut_motion_lets_a_robot_leave_an_obstacle() -> None:
    field = ObstacleField([SQUARE])
    new_end, hit = field.cut_motion([[2.9, 0.0]], [[3.2, 0.0]], 0.01)
    np.testing.assert_allclose(new_end, [[3.2, 0.0]])
    assert not hit.any()


def test_cut_motion_stops_before_the_nearer_of_two_obstacles() -> None:
    field = ObstacleField([Obstacle.rectangle(4.0, 5.0, -1.0, 1.0), SQUARE])
    new_end, hit = field.cut_motion([[0.0, 0.0]], [[6.0, 0.0]], 0.1)
    np.testing.assert_allclose(new_end, [[1.9, 0.0]])
    assert hit.all()


def test_random_moves_never_end_inside_an_obstacle() -> None:
    rng = np.random.default_rng(3)
    field = ObstacleField(mixed_obstacles())
    region = union(field)
    margin = 1e-3
    positions = rng.uniform(-6.5, 6.5, (4000, 2))
    positions = positions[~shapely.contains_xy(region, positions[:, 0], positions[:, 1])][:2000]
    assert len(positions) == 2000
    # Half the robots walk towards a vertex (the hard case), half in random directions.
    vertices = np.concatenate(field.polygons)
    targets = vertices[rng.integers(0, len(vertices), len(positions))]
    heading = targets - positions
    heading[1::2] = rng.normal(size=heading[1::2].shape)
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    n_hits = 0
    for _ in range(30):
        step = 0.3 * heading + rng.normal(scale=0.05, size=heading.shape)
        new, hit = field.cut_motion(positions, positions + step, margin)
        n_hits += int(hit.sum())
        # The stop point lies on the intended segment.
        moved = np.linalg.norm(new - positions, axis=1)
        assert np.all(moved <= np.linalg.norm(step, axis=1) + 1e-12)
        assert not shapely.contains_xy(region, new[:, 0], new[:, 1]).any()
        assert not field.contains(new).any()
        positions = new
    assert n_hits > 1000  # the fuzz really drove robots into walls


# ---- push_out ----------------------------------------------------------------------------
def test_push_out_moves_to_nearest_side_plus_margin() -> None:
    field = ObstacleField([SQUARE])
    points = np.array([[2.1, 0.2], [2.5, 0.45], [2.8, -0.3], [0.0, 0.0], [2.0, 0.0]])
    new, pushed = field.push_out(points, 0.05)
    expected = np.array([[1.95, 0.2], [2.5, 0.55], [3.05, -0.3], [0.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(new, expected, atol=1e-12)
    np.testing.assert_array_equal(pushed, [True, True, True, False, False])


def test_push_out_at_a_reflex_corner_and_a_narrow_gap() -> None:
    # Near the L's inner corner (1, 1) the nearest boundary point is the corner itself; the
    # point leaves along the notch's bisector to `margin` from both edges.
    field = ObstacleField([L_SHAPE])
    new, pushed = field.push_out([[0.9, 0.9]], 0.01)
    np.testing.assert_allclose(new, [[1.01, 1.01]])
    assert pushed.all()
    # A notch of 74° (< 90°): continuing through the reflex vertex would re-enter the
    # polygon; the miter point is `margin` clear of both edges.
    notched = Obstacle(np.array([[3.0, 1.0], [5.5, 2.0], [4.0, 2.2], [5.0, 4.5], [3.2, 3.0]]))
    point = np.array([[3.62, 2.29]])
    new, pushed = ObstacleField([notched]).push_out(point, 0.01)
    boundary = shapely.Polygon(notched.vertices).boundary
    assert pushed.all()
    assert not shapely.contains_xy(shapely.Polygon(notched.vertices), new[:, 0], new[:, 1]).any()
    assert shapely.distance(boundary, shapely.points(new))[0] == pytest.approx(0.01)
    depth = shapely.distance(boundary, shapely.points(point))[0]
    assert np.linalg.norm(new - point) < depth + 2 * 0.01
    # A gap (0.05) narrower than the margin (0.1): the point must not be bounced between
    # the two obstacles but leave both.
    gap = ObstacleField(
        [Obstacle.rectangle(0.0, 1.0, 0.0, 1.0), Obstacle.rectangle(1.05, 3.0, -2.0, 3.0)]
    )
    new, pushed = gap.push_out([[0.98, 0.6]], 0.1)
    np.testing.assert_allclose(new, [[0.98, 1.1]])
    assert pushed.all()
    assert not gap.contains(new).any()


def test_push_out_random_points_all_leave_the_obstacles() -> None:
    rng = np.random.default_rng(4)
    field = ObstacleField(mixed_obstacles())
    region = union(field)
    points = rng.uniform(-6.0, 6.0, (3000, 2))
    margin = 0.01
    new, pushed = field.push_out(points, margin)
    inside = shapely.contains_xy(region, points[:, 0], points[:, 1])
    np.testing.assert_array_equal(pushed, inside)
    np.testing.assert_array_equal(new[~inside], points[~inside])
    assert not shapely.contains_xy(region, new[:, 0], new[:, 1]).any()
    # Pushed points sit `margin` from the boundary point they left by; closer to the
    # boundary only when they leave through a reflex corner (the star's inner corners),
    # where the gap between the two edges is narrower than a disc of radius margin.
    distance = shapely.distance(region.boundary, shapely.points(new[inside]))
    assert np.all(distance > 0.1 * margin)
    assert np.all(distance <= margin + 1e-9)
    assert np.mean(np.isclose(distance, margin)) > 0.85
    travelled = np.linalg.norm(new[inside] - points[inside], axis=1)
    depth = shapely.distance(region.boundary, shapely.points(points[inside]))
    # Leaving through a notch costs at most margin / sin(half the notch angle) (< 3 margin
    # for these shapes) beyond the depth.
    assert np.all(travelled <= depth + 3.0 * margin)


# ---- empty field, moving obstacles -----------------------------------------------------
def test_empty_field_answers_as_if_there_were_no_obstacles() -> None:
    field = ObstacleField([])
    points = np.array([[0.0, 0.0], [1.0, 2.0]])
    np.testing.assert_array_equal(field.contains(points), [False, False])
    np.testing.assert_array_equal(field.lidar(points, ray_directions(5), 3.5), np.full((2, 5), 3.5))
    end, hit = field.cut_motion(points, points + 0.1, 0.01)
    np.testing.assert_allclose(end, points + 0.1)
    assert not hit.any()
    new, pushed = field.push_out(points, 0.01)
    np.testing.assert_array_equal(new, points)
    assert not pushed.any()
    assert field.polygons == []
    field.update(10)
    # No robots at all must work too.
    assert ObstacleField([SQUARE]).lidar(np.zeros((0, 2)), np.zeros((0, 4, 2)), 1.0).shape == (0, 4)


def test_moving_obstacle_update_moves_only_its_edges() -> None:
    patrol = Patrol(start=(0.0, 0.0), end=(0.0, 4.0), speed=0.5)
    moving = Obstacle.rectangle(-0.5, 0.5, 2.0, 3.0, motion=patrol)
    static = Obstacle.rectangle(5.0, 6.0, 0.0, 1.0)
    field = ObstacleField([moving, static])
    up = np.array([[[0.0, 1.0]]])
    origin = np.array([[0.0, 0.0]])
    assert field.lidar(origin, up, 10.0)[0, 0] == pytest.approx(2.0)
    field.update(4)  # offset (0, 2)
    assert field.lidar(origin, up, 10.0)[0, 0] == pytest.approx(4.0)
    np.testing.assert_allclose(field.polygons[0], moving.vertices + np.array([0.0, 2.0]))
    np.testing.assert_allclose(field.polygons[1], static.vertices)
    # A robot the obstacle ran over is inside and gets pushed out.
    assert field.contains([[0.0, 4.5]]).all()
    new, pushed = field.push_out([[0.0, 4.1]], 0.01)
    np.testing.assert_allclose(new, [[0.0, 3.99]])
    assert pushed.all()
    field.update(16)  # full period: back at the start
    assert field.lidar(origin, up, 10.0)[0, 0] == pytest.approx(2.0)


def test_polygons_are_copies() -> None:
    field = ObstacleField([SQUARE])
    field.polygons[0][:] = 100.0
    assert field.lidar(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), 5.0)[0, 0] == 2.0


def test_obstacle_field_pickle_and_deepcopy_round_trip() -> None:
    patrol = Patrol(start=(0.0, 0.0), end=(2.0, 0.0), speed=0.25)
    field = ObstacleField([Obstacle(L_SHAPE.vertices, patrol), SQUARE])
    field.update(3)
    origins = np.array([[-1.0, 0.5], [1.5, 1.5], [4.0, 0.0]])
    dirs = ray_directions(16)
    for clone in (pickle.loads(pickle.dumps(field)), copy.deepcopy(field)):
        np.testing.assert_array_equal(clone.polygons[0], field.polygons[0])
        np.testing.assert_array_equal(
            clone.lidar(origins, dirs, 3.5), field.lidar(origins, dirs, 3.5)
        )
        clone.update(5)
        field_later = copy.deepcopy(field)
        field_later.update(5)
        np.testing.assert_array_equal(clone.polygons[0], field_later.polygons[0])
        # The original is untouched by its clone's update.
        np.testing.assert_allclose(field.polygons[0], L_SHAPE.vertices + np.array([0.75, 0.0]))


def test_obstacle_field_rejects_non_obstacles() -> None:
    with pytest.raises(ValueError, match="Obstacle"):
        ObstacleField([SQUARE.vertices])  # type: ignore[list-item]


def test_negative_margins_and_ranges_raise() -> None:
    field = ObstacleField([SQUARE])
    with pytest.raises(ValueError, match="margin"):
        field.cut_motion([[0.0, 0.0]], [[1.0, 0.0]], -0.1)
    with pytest.raises(ValueError, match="margin"):
        field.push_out([[0.0, 0.0]], float("nan"))
    with pytest.raises(ValueError, match="max_range"):
        field.lidar([[0.0, 0.0]], [[1.0, 0.0]], -1.0)


# ---- inputs: NumPy scalars accepted, non-real values refused -----------------------------
def test_patrol_accepts_numpy_scalars_and_stores_python_floats() -> None:
    patrol = Patrol(
        np.array([np.float32(1.0), 0]), (np.int64(2), np.float64(0.5)), np.float32(0.25)
    )
    assert patrol == Patrol((1.0, 0.0), (2.0, 0.5), 0.25)
    assert type(patrol.speed) is float and all(type(v) is float for v in patrol.end)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"start": (1 + 2j, 0.0)}, "Patrol.start"),
        ({"start": (True, False)}, "Patrol.start"),
        ({"end": (0.0, float("inf"))}, "Patrol.end"),
        ({"speed": True}, "Patrol.speed"),
        ({"speed": np.float64("nan")}, "Patrol.speed"),
    ],
)
def test_patrol_refuses_non_real_values(kwargs: dict, name: str) -> None:
    args = {"start": (0.0, 0.0), "end": (1.0, 0.0), "speed": 0.1, **kwargs}
    with pytest.raises(ValueError, match=name):
        Patrol(**args)


@pytest.mark.parametrize("dtype", [complex, bool])
def test_obstacle_vertices_must_be_real_numbers(dtype: type) -> None:
    ring = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=dtype)
    with pytest.raises(ValueError, match="real numbers"):
        Obstacle(ring)
