"""Tests of swarm_env.render: frames from hand-built worlds with known pixel answers.

Known geometry used throughout: ``size=(200, 200)`` and ``bounds=(-3, 3, -3, 3)`` give a
margin of 10 px and a scale of 30 px per world unit, so world (x, y) falls in pixel column
``floor(10 + (x + 3)·30)`` and row ``floor(10 + (3 - y)·30)``; world (0, 0) is pixel (100, 100).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_env import render
from swarm_env.render import (
    BACKGROUND,
    GOAL_COLOR,
    LINK_COLOR,
    OBSTACLE_COLOR,
    PALETTE,
    ROBOT_COLOR,
    SENSING_COLOR,
    HumanViewer,
    RenderSpec,
    add_legend,
    legend_strip,
    palette_legend,
    render_frame,
    save_video,
    world_bounds,
)

SIZE = (200, 200)
BOUNDS = (-3.0, 3.0, -3.0, 3.0)
EAST = np.array([1.0, 0.0])


def pixel(x: float, y: float) -> tuple[int, int]:
    """(row, column) of world (x, y) under SIZE and BOUNDS."""
    return int(np.floor(10 + (3 - y) * 30)), int(np.floor(10 + (x + 3) * 30))


def spec_of(positions: list[list[float]] | np.ndarray, **kwargs: object) -> RenderSpec:
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    fields: dict[str, object] = {"polygons": [], "goal_dir": EAST, "bounds": BOUNDS}
    fields.update(kwargs)
    return RenderSpec(positions=pos, **fields)  # type: ignore[arg-type]


def count(frame: np.ndarray, color: tuple[int, int, int] | np.ndarray) -> int:
    return int(np.all(frame == np.asarray(color, dtype=np.uint8), axis=-1).sum())


def ink(frame: np.ndarray) -> int:
    """Number of non-background pixels."""
    return int(np.any(frame != np.asarray(BACKGROUND, dtype=np.uint8), axis=-1).sum())


def hex_patch(rings: int) -> np.ndarray:
    """A triangular-lattice patch of spacing d_u = 1: 1, 7, 19, ... robots."""
    i, j = np.mgrid[-rings : rings + 1, -rings : rings + 1]
    keep = np.abs(i + j) <= rings
    i, j = i[keep], j[keep]
    return np.c_[i + 0.5 * j, j * np.sqrt(3) / 2].astype(np.float64)


# ---- frames ------------------------------------------------------------------------------
def test_frame_shape_and_dtype_follow_width_height() -> None:
    frame = render_frame(spec_of([[0, 0]]), size=(200, 120))
    assert frame.shape == (120, 200, 3)
    assert frame.dtype == np.uint8
    assert render_frame(spec_of([[0, 0]])).shape == (640, 640, 3)


def test_single_robot_at_centre_with_background_corners() -> None:
    frame = render_frame(spec_of([[0, 0]]), size=SIZE)
    assert tuple(frame[100, 100]) == ROBOT_COLOR
    for row, col in ((0, 0), (0, -1), (-1, 0), (-1, -1)):
        assert tuple(frame[row, col]) == BACKGROUND
    # Radius 0.15·d_u·30 px = 4.5 px: the disc is the 69 pixels with dx²+dy² <= 20.25.
    assert count(frame, ROBOT_COLOR) == 69


def test_robot_radius_is_at_least_two_pixels() -> None:
    # 100 world units across 180 px: 0.15 d_u would be 0.27 px; the floor of 2 px gives the
    # 13 pixels with dx²+dy² <= 4.
    spec = spec_of([[0, 0]], bounds=(-50.0, 50.0, -50.0, 50.0))
    assert count(render_frame(spec, size=SIZE), ROBOT_COLOR) == 13


def test_world_y_points_up_and_x_right() -> None:
    frame = render_frame(spec_of([[1.5, 2.0]]), size=SIZE)
    row, col = pixel(1.5, 2.0)
    assert tuple(frame[row, col]) == ROBOT_COLOR
    mirrored = pixel(1.5, -2.0)
    assert tuple(frame[mirrored]) == BACKGROUND


def test_labels_map_to_palette_modulo_its_length() -> None:
    frame = render_frame(spec_of([[0, 0], [1.5, 1.5]], colors=np.array([1, 10])), size=SIZE)
    assert tuple(frame[100, 100]) == tuple(PALETTE[1])
    assert tuple(frame[pixel(1.5, 1.5)]) == tuple(PALETTE[10 % len(PALETTE)])
    assert count(frame, ROBOT_COLOR) == 0


def test_palette_legend_gives_the_colour_each_label_is_drawn_in() -> None:
    names = [f"label {k}" for k in range(len(PALETTE) + 2)]  # wraps round the palette
    legend = palette_legend(names)
    assert [name for name, _ in legend] == names
    labels = np.arange(len(names))
    positions = np.c_[np.linspace(-2.5, 2.5, len(names)), np.zeros(len(names))]
    frame = render_frame(spec_of(positions, colors=labels), size=SIZE)
    for (x, y), (_, colour) in zip(positions, legend):
        assert tuple(frame[pixel(x, y)]) == colour


def test_legend_strip_shows_the_title_and_a_swatch_of_each_colour() -> None:
    entries = palette_legend(["maintenance", "partition", "unification", "isolated"])
    strip = legend_strip(640, entries, title="policy: rules")
    assert strip.dtype == np.uint8 and strip.ndim == 3 and strip.shape[1:] == (640, 3)
    for _, colour in entries:
        assert count(strip, colour) > 20, colour
    # Text is drawn left to right: the title first, in black, before any swatch.
    dark = np.flatnonzero(np.all(strip < 60, axis=-1).any(axis=0))
    first_swatch = min(
        int(np.flatnonzero(np.all(strip == colour, axis=-1).any(axis=0))[0])
        for _, colour in entries
    )
    assert dark.size and dark[0] < first_swatch
    # Without entries only the title is drawn; without either the strip is blank but for
    # the line that sets it off from the frame.
    titled = legend_strip(640, [], title="policy: zero")
    assert all(count(titled, colour) == 0 for _, colour in entries) and ink(titled[2:]) > 0
    assert ink(legend_strip(640, [])[2:]) == 0


def test_legend_strip_wraps_onto_more_rows_when_narrow_and_keeps_every_entry() -> None:
    entries = palette_legend(["maintenance", "partition", "unification", "isolated"])
    wide = legend_strip(640, entries, title="policy: rules")
    narrow = legend_strip(160, entries, title="policy: rules")
    assert narrow.shape[0] > wide.shape[0]
    for _, colour in entries:
        assert count(narrow, colour) > 0, colour


@pytest.mark.parametrize(
    ("colour", "width", "message"),
    [
        ((0, 0, 256), 640, "colour of 'x' must be 3 ints in 0..255"),
        ((0.5, 0, 0), 640, "colour of 'x' must be 3 ints in 0..255"),
        ((1, 2), 640, "colour of 'x' must be 3 ints in 0..255"),
        ((1, 2, 3), 8, "width must be >= 16"),
    ],
)
def test_legend_strip_refuses_a_bad_colour_or_width(
    colour: tuple[int, int, int], width: int, message: str
) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        legend_strip(width, [("x", colour)])


def test_add_legend_puts_the_strip_under_the_frame_untouched() -> None:
    frame = render_frame(spec_of([[0, 0]], caption="t = 1 s"), size=SIZE)
    strip = legend_strip(SIZE[0], palette_legend(["a", "b"]))
    framed = add_legend(frame, strip)
    assert framed.shape == (SIZE[1] + strip.shape[0], SIZE[0], 3)
    assert np.array_equal(framed[: SIZE[1]], frame) and np.array_equal(framed[SIZE[1] :], strip)
    with pytest.raises(ValueError, match="does not fit"):
        add_legend(frame, legend_strip(SIZE[0] + 1, []))
    with pytest.raises(ValueError, match="frame must be"):
        add_legend(frame[..., 0], strip)


def test_obstacle_region_is_grey_and_outside_is_not() -> None:
    square = np.array([[1.0, -2.5], [2.5, -2.5], [2.5, -1.0], [1.0, -1.0]])
    frame = render_frame(spec_of([[0, 0]], polygons=[square]), size=SIZE)
    assert tuple(frame[pixel(1.75, -1.75)]) == OBSTACLE_COLOR
    assert tuple(frame[pixel(1.75, 1.75)]) == BACKGROUND  # the mirror image above the x axis
    # About 1.5·30 = 45 px square, minus its one-pixel outline.
    assert 40 * 40 <= count(frame, OBSTACLE_COLOR) <= 46 * 46


def test_degenerate_polygons_are_skipped() -> None:
    spec = spec_of([[0, 0]], polygons=[np.empty((0, 2)), np.array([[0.0, 0.0], [1.0, 1.0]])])
    assert np.array_equal(render_frame(spec, size=SIZE), render_frame(spec_of([[0, 0]]), SIZE))


def test_more_robots_give_more_non_background_pixels() -> None:
    counts = [ink(render_frame(spec_of(hex_patch(r)), size=SIZE)) for r in (0, 1, 2)]
    assert counts[0] < counts[1] < counts[2]


@pytest.mark.parametrize(
    ("distance", "linked"),
    [(1.0, True), (1.05, True), (0.95, True), (1.15, False), (0.85, False), (2.0, False)],
)
def test_link_drawn_only_between_robots_at_about_d_u(distance: float, linked: bool) -> None:
    half = distance / 2
    frame = render_frame(spec_of([[-half, 0], [half, 0]]), size=SIZE)
    # The segment's pixels between the two discs (radius 4.5 px) on row 100.
    left = pixel(-half, 0)[1] + 6
    right = pixel(half, 0)[1] - 6
    segment = frame[100, left : right + 1]
    assert len(segment) > 10
    on_link = int(np.all(segment == LINK_COLOR, axis=-1).sum())
    if linked:
        assert on_link == len(segment)
    else:
        assert on_link == 0
        assert count(frame, LINK_COLOR) == 0


def test_link_tolerance_is_taken_from_the_spec() -> None:
    wide = spec_of([[-0.6, 0], [0.6, 0]], link_tolerance=0.25)
    narrow = spec_of([[-0.6, 0], [0.6, 0]], link_tolerance=0.1)
    assert count(render_frame(wide, size=SIZE), LINK_COLOR) > 20
    assert count(render_frame(narrow, size=SIZE), LINK_COLOR) == 0


def test_lattice_links_count_matches_lattice() -> None:
    # A hexagon of 7 robots has 12 links of length d_u: 6 spokes and 6 rim edges. Each link
    # shows about 30 - 2·4.5 = 21 link pixels between its discs.
    frame = render_frame(spec_of(hex_patch(1)), size=SIZE)
    assert 12 * 15 <= count(frame, LINK_COLOR) <= 12 * 30


def test_goal_line_is_dashed_on_p_dot_g_equals_offset() -> None:
    frame = render_frame(spec_of([[0, 0]], goal_offset=1.0), size=SIZE)
    column = pixel(1.0, 0)[1]
    rows = frame[60:, column]  # below the goal arrow in the top-right corner
    on_line = int(np.all(rows == GOAL_COLOR, axis=-1).sum())
    # 8 px dashes, 6 px gaps: a bit over half of the column, never all or none of it.
    assert 0.4 * len(rows) < on_line < 0.75 * len(rows)
    assert count(frame[60:, : column - 1], GOAL_COLOR) == 0
    assert count(frame[60:, column + 3 :], GOAL_COLOR) == 0


def test_goal_line_follows_goal_direction() -> None:
    north = np.array([0.0, 1.0])
    frame = render_frame(spec_of([[0, 0]], goal_dir=north, goal_offset=-1.0), size=SIZE)
    row = pixel(0, -1.0)[0]
    assert count(frame[row : row + 2, :150], GOAL_COLOR) > 40
    assert count(frame[60 : row - 1], GOAL_COLOR) == 0


def test_no_goal_line_without_offset_or_out_of_view() -> None:
    for offset in (None, 50.0):
        frame = render_frame(spec_of([[0, 0]], goal_offset=offset), size=SIZE)
        assert count(frame[60:], GOAL_COLOR) == 0


def test_goal_arrow_points_along_goal_direction() -> None:
    def centroid(goal: list[float]) -> np.ndarray:
        frame = render_frame(spec_of([], goal_dir=np.array(goal)), size=SIZE)
        rows, cols = np.nonzero(np.all(frame == GOAL_COLOR, axis=-1))
        assert len(rows) > 20
        assert rows.max() < 60 and cols.min() > 140  # in the top-right corner
        return np.array([cols.mean(), rows.mean()])

    # The filled head pulls the arrow's centroid towards its tip.
    assert centroid([1, 0])[0] > centroid([-1, 0])[0] + 2
    assert centroid([0, 1])[1] < centroid([0, -1])[1] - 2  # world up is pixel up
    # Only the direction counts, not the length.
    assert np.allclose(centroid([0, 3]), centroid([0, 1]))


def test_caption_is_drawn_top_left() -> None:
    plain = render_frame(spec_of([[0, 0]]), size=SIZE)
    captioned = render_frame(spec_of([[0, 0]], caption="t = 12.3 s   swarms: 2"), size=SIZE)
    assert ink(plain[:20, :100]) == 0
    dark = np.all(captioned[:20, :100] < 100, axis=-1).sum()
    assert dark > 30
    assert np.array_equal(plain[30:], captioned[30:])


def test_sensing_circle_of_robot_zero() -> None:
    frame = render_frame(spec_of([[0, 0], [0.5, 2.5]], sensing_radius=2.0), size=SIZE)
    row, col = pixel(2.0, 0)
    assert count(frame[row - 1 : row + 2, col - 1 : col + 2], SENSING_COLOR) > 0
    row, col = pixel(0, -2.0)
    assert count(frame[row - 1 : row + 2, col - 1 : col + 2], SENSING_COLOR) > 0
    assert count(render_frame(spec_of([[0, 0]]), size=SIZE), SENSING_COLOR) == 0


def test_same_spec_gives_identical_frame_and_spec_is_untouched() -> None:
    rng = np.random.default_rng(3)
    positions = rng.uniform(-3, 3, size=(500, 2))
    keep = positions.copy()
    spec = spec_of(
        positions,
        polygons=[np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])],
        colors=rng.integers(0, 5, size=500),
        caption="t = 1.0 s",
        goal_offset=0.5,
        sensing_radius=3.5,
    )
    first = render_frame(spec, size=SIZE)
    assert np.array_equal(first, render_frame(spec, size=SIZE))
    assert np.array_equal(positions, keep)


def test_large_swarm_renders() -> None:
    positions = hex_patch(58)[:10_000]
    assert len(positions) == 10_000
    spec = RenderSpec(positions, [], EAST, world_bounds(positions, []), caption="N = 10000")
    frame = render_frame(spec, size=(320, 320))
    assert frame.shape == (320, 320, 3)
    assert ink(frame) > 0.3 * 320 * 320


def test_no_robots_and_nonfinite_or_offscreen_robots() -> None:
    empty = render_frame(spec_of([]), size=SIZE)
    assert count(empty, ROBOT_COLOR) == 0
    one = render_frame(spec_of([[0, 0]]), size=SIZE)
    odd = render_frame(spec_of([[0, 0], [np.nan, 1.0], [1e12, -1e12]]), size=SIZE)
    assert np.array_equal(one, odd)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"positions": np.zeros((3, 3))}, "positions"),
        ({"colors": np.zeros(2, dtype=int)}, "colors"),
        ({"colors": np.zeros(1)}, "colors"),
        ({"goal_dir": np.zeros(3)}, "goal_dir"),
        ({"bounds": (1.0, 1.0, 0.0, 1.0)}, "bounds"),
        ({"bounds": (0.0, np.inf, 0.0, 1.0)}, "bounds"),
        ({"d_u": 0.0}, "d_u"),
    ],
)
def test_bad_spec_raises_naming_the_field(change: dict[str, object], message: str) -> None:
    fields: dict[str, object] = {
        "positions": np.zeros((1, 2)),
        "polygons": [],
        "goal_dir": EAST,
        "bounds": BOUNDS,
    }
    fields.update(change)
    with pytest.raises(ValueError, match=message):
        render_frame(RenderSpec(**fields), size=SIZE)  # type: ignore[arg-type]


def test_too_small_size_raises() -> None:
    with pytest.raises(ValueError, match="size"):
        render_frame(spec_of([[0, 0]]), size=(8, 200))


# ---- world_bounds ------------------------------------------------------------------------
def test_world_bounds_is_a_square_around_robots_and_obstacles() -> None:
    assert world_bounds(np.array([[0.0, 0.0], [4.0, 2.0]]), [], margin=1.0) == (
        -1.0,
        5.0,
        -2.0,
        4.0,
    )
    polygon = np.array([[0.0, 10.0], [1.0, 10.0], [1.0, 11.0]])
    xmin, xmax, ymin, ymax = world_bounds(np.array([[0.0, 0.0]]), [polygon], margin=0.0)
    assert (ymin, ymax) == (0.0, 11.0)
    assert xmax - xmin == pytest.approx(11.0)
    assert 0.5 * (xmin + xmax) == pytest.approx(0.5)


def test_world_bounds_degenerate_inputs() -> None:
    assert world_bounds(np.empty((0, 2)), [], margin=2.0) == (-2.0, 2.0, -2.0, 2.0)
    xmin, xmax, ymin, ymax = world_bounds(np.array([[3.0, 4.0], [np.nan, 0.0]]), [], margin=0)
    assert xmax > xmin and ymax > ymin
    assert (0.5 * (xmin + xmax), 0.5 * (ymin + ymax)) == (3.0, 4.0)
    with pytest.raises(ValueError, match="margin"):
        world_bounds(np.zeros((1, 2)), [], margin=-1.0)


# ---- video -------------------------------------------------------------------------------
def moving_frames(n: int, size: tuple[int, int]) -> list[np.ndarray]:
    """n distinct frames: one robot moving right."""
    return [render_frame(spec_of([[-2.0 + k, 0.0]]), size=size) for k in range(n)]


def test_gif_round_trip_loops_forever(tmp_path: Path) -> None:
    import imageio.v3 as iio
    from PIL import Image

    frames = moving_frames(5, (64, 48))
    path = save_video(iter(frames), tmp_path / "nested" / "dir" / "run.gif", fps=5)
    assert path == tmp_path / "nested" / "dir" / "run.gif"
    back = iio.imread(path, index=None, plugin="pillow", mode="RGB")
    assert back.shape == (5, 48, 64, 3)
    # Few colours: GIF's palette holds them exactly.
    assert np.abs(back.astype(int) - np.stack(frames).astype(int)).mean() < 1.0
    with Image.open(path) as gif:
        assert gif.info["loop"] == 0
        assert gif.info["duration"] == 200


def test_mp4_round_trip_pads_odd_sizes(tmp_path: Path) -> None:
    import imageio.v3 as iio

    frames = moving_frames(5, (65, 49))
    path = save_video(frames, tmp_path / "run.MP4", fps=10)
    back = iio.imread(path, index=None, plugin="FFMPEG")
    assert back.shape == (5, 50, 66, 3)
    # Lossy, but each frame must be closest to its own original (order kept, not garbled).
    original = np.stack(frames).astype(float)
    decoded = back[:, :49, :65].astype(float)
    errors = np.abs(decoded[:, None] - original[None]).mean(axis=(2, 3, 4))
    assert np.array_equal(errors.argmin(axis=1), np.arange(5))
    assert errors.diagonal().max() < 8.0


def test_bad_suffix_raises_naming_allowed_ones(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"\.gif.*\.mp4"):
        save_video(moving_frames(1, (32, 32)), tmp_path / "run.avi")
    with pytest.raises(ValueError, match="allowed"):
        save_video(moving_frames(1, (32, 32)), tmp_path / "run")
    assert list(tmp_path.iterdir()) == []


def test_empty_or_bad_frames_raise(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least one frame"):
        save_video([], tmp_path / "run.gif")
    with pytest.raises(ValueError, match="at least one frame"):
        save_video(iter([]), tmp_path / "sub" / "run.mp4")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="uint8"):
        save_video([np.zeros((16, 16, 3))], tmp_path / "run.gif")
    with pytest.raises(ValueError, match="shape"):
        save_video(
            [np.zeros((16, 16, 3), np.uint8), np.zeros((16, 18, 3), np.uint8)],
            tmp_path / "run.gif",
        )
    with pytest.raises(ValueError, match="fps"):
        save_video(moving_frames(1, (32, 32)), tmp_path / "run.gif", fps=0)


# ---- human window ------------------------------------------------------------------------
def test_human_viewer_headless(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    pygame = pytest.importorskip("pygame")
    viewer = HumanViewer(size=(64, 48), fps=1000)
    assert not viewer.is_open  # lazy: no window before the first frame
    frame = moving_frames(1, (64, 48))[0]
    viewer.show(frame)
    assert viewer.is_open
    shown = pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)
    assert np.array_equal(shown, frame)
    viewer.show(moving_frames(1, (128, 96))[0])  # another size is scaled to the window
    assert pygame.display.get_surface().get_size() == (64, 48)
    viewer.close()
    viewer.close()
    assert not viewer.is_open
    assert not pygame.display.get_init()


def test_human_viewer_stops_when_the_user_closes_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    pygame = pytest.importorskip("pygame")
    frame = moving_frames(1, (32, 32))[0]
    with HumanViewer(size=(32, 32), fps=None) as viewer:
        viewer.show(frame)
        pygame.event.post(pygame.event.Event(pygame.QUIT))
        viewer.show(frame)
        assert viewer.user_closed and not viewer.is_open
        viewer.show(frame)  # no window pops up again
        assert not viewer.is_open
    assert not pygame.display.get_init()


def test_human_viewer_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="fps"):
        HumanViewer(fps=0)
    with pytest.raises(ValueError, match="frame"):
        HumanViewer().show(np.zeros((4, 4)))


def test_heavy_imports_are_lazy() -> None:
    # Load the module file alone (not the package), so only render's own imports count.
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('r', {render.__file__!r})\n"
        "module = importlib.util.module_from_spec(spec)\n"
        "sys.modules['r'] = module\n"
        "spec.loader.exec_module(module)\n"
        "heavy = [m for m in ('pygame', 'imageio', 'imageio_ffmpeg', 'PIL', 'matplotlib')"
        " if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
