"""Rendering: pure functions from world state to RGB frames, a human window, video writers.

The environment builds a :class:`RenderSpec` from its world each time it renders and passes
it to :func:`render_frame`, which returns an ``(H, W, 3)`` ``uint8`` array. Nothing here
reads or changes the world, so rendering can never alter a rollout, and no observation
ever comes from the renderer (the fault of PettingZoo's pistonball, whose observations are
read from its frames).

Drawing is headless and fast: obstacles, the sensing circle and text go through PIL's
``ImageDraw``; robots and links, whose count grows with N, are stamped into the pixel array
with numpy fancy indexing (no Python loop over robots or links), and the lattice links are
found with ``scipy.spatial.cKDTree.query_pairs`` (no N² distance matrix at large N).

pygame (the human window) and imageio / imageio-ffmpeg (GIF / MP4) are optional extras of
the package and are imported only inside the functions that need them.

Layers, bottom to top: background, obstacles, the sensing circle of robot 0, the dashed goal
line, lattice links, robots, the light source (a star where it lies in the frame, else an
arrow at the frame's edge pointing to it), then the overlays (goal arrow with its label,
caption).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from PIL import ImageFont

# ---- colours (RGB) -------------------------------------------------------------------------
# Public so that tests and users can find what a pixel shows.
BACKGROUND = (255, 255, 255)
ROBOT_COLOR = (31, 119, 180)  # = PALETTE[0], the colour of label 0
LINK_COLOR = (150, 175, 200)
OBSTACLE_COLOR = (150, 150, 150)
OBSTACLE_OUTLINE = (90, 90, 90)
GOAL_COLOR = (44, 160, 44)  # goal arrow and dashed goal line
LIGHT_COLOR = (230, 170, 0)  # the light source (goal point) and its edge arrow
LIGHT_OUTLINE = (120, 80, 0)
SENSING_COLOR = (215, 215, 235)
TEXT_COLOR = (0, 0, 0)
# Label colours for ``RenderSpec.colors``: matplotlib's tab10 without its grey, which would
# be mistaken for an obstacle. Labels index it modulo its length.
PALETTE = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (188, 189, 34),
        (23, 190, 207),
    ],
    dtype=np.uint8,
)

VIDEO_SUFFIXES = (".gif", ".mp4")

# Pixel budget for one batch of stamped pixels: bounds the temporary index arrays when many
# robots get large discs (e.g. 10,000 robots drawn in a small area).
_STAMP_BATCH_PIXELS = 1 << 21


@dataclass
class RenderSpec:
    """What one frame shows; the environment builds it from its world at each render call.

    Attributes:
        positions: ``(N, 2)`` robot positions in the world frame (N may be 0).
        polygons: current obstacle vertices, each an ``(M, 2)`` array (M >= 3 to be drawn).
        goal_dir: ``(2,)`` the scenario's goal axis G (paper §5); normalised here, so any
            non-zero vector works. Drawn as an arrow in the top-right corner labelled "goal".
        bounds: ``(xmin, xmax, ymin, ymax)`` of the world area to draw; a pixel margin is
            added around it and the aspect ratio is kept (see :func:`world_bounds`).
        d_u: the uniform distance d_u (paper §2): sets robot size and which links are drawn.
        link_tolerance: a link is drawn between two robots whose distance lies within
            ``d_u·(1 ± link_tolerance)``, i.e. lattice links at about d_u.
        goal_offset: if given, the goal line ``p·G = goal_offset`` is drawn dashed.
        colors: optional ``(N,)`` integer labels (behaviour, swarm id, ...) mapped to
            :data:`PALETTE` modulo its length; None draws every robot in ``ROBOT_COLOR``.
        caption: text drawn top-left, e.g. ``"t = 12.3 s   swarms: 2"``.
        sensing_radius: if given, the sensing boundary SB of robot 0 is drawn faintly.
        goal_point: ``(2,)`` the light source (a point goal), or None (at infinity). Drawn
            as a star with a dark outline when it lies in the frame, else as an arrow on the
            frame's edge pointing to it.
    """

    positions: np.ndarray
    polygons: list[np.ndarray]
    goal_dir: np.ndarray
    bounds: tuple[float, float, float, float]
    d_u: float = 1.0
    link_tolerance: float = 0.1
    goal_offset: float | None = None
    colors: np.ndarray | None = None
    caption: str = ""
    sensing_radius: float | None = None
    goal_point: np.ndarray | None = None


@dataclass(frozen=True)
class _Transform:
    """World -> pixel map: uniform scale (aspect kept), y axis pointing up in the world."""

    scale: float  # pixels per world unit
    x0: float  # pixel x of world x = xmin
    y0: float  # pixel y of world y = ymax
    xmin: float
    ymax: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Map ``(..., 2)`` world points to continuous ``(..., 2)`` pixel (x, y) coordinates."""
        out = np.empty(points.shape, dtype=np.float64)
        out[..., 0] = self.x0 + (points[..., 0] - self.xmin) * self.scale
        out[..., 1] = self.y0 + (self.ymax - points[..., 1]) * self.scale
        return out

    def to_world(self, pixels: np.ndarray) -> np.ndarray:
        """Inverse of ``__call__``: continuous pixel (x, y) to world points."""
        out = np.empty(pixels.shape, dtype=np.float64)
        out[..., 0] = self.xmin + (pixels[..., 0] - self.x0) / self.scale
        out[..., 1] = self.ymax - (pixels[..., 1] - self.y0) / self.scale
        return out


def _make_transform(
    bounds: tuple[float, float, float, float], width: int, height: int, margin: int
) -> _Transform:
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    if not all(math.isfinite(b) for b in (xmin, xmax, ymin, ymax)):
        raise ValueError(f"bounds must be finite, got {bounds!r}")
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"bounds must satisfy xmin < xmax and ymin < ymax, got {bounds!r}")
    span_x, span_y = xmax - xmin, ymax - ymin
    scale = min((width - 2 * margin) / span_x, (height - 2 * margin) / span_y)
    # Centre the drawn area; the longer relative side fills the frame up to the margin.
    x0 = 0.5 * (width - scale * span_x)
    y0 = 0.5 * (height - scale * span_y)
    return _Transform(scale=scale, x0=x0, y0=y0, xmin=xmin, ymax=ymax)


def world_bounds(
    positions: np.ndarray, polygons: Sequence[np.ndarray], margin: float = 2.0
) -> tuple[float, float, float, float]:
    """A square box ``(xmin, xmax, ymin, ymax)`` around the robots and obstacles.

    The box holds every finite robot position and obstacle vertex, widened by ``margin``
    world units on each side, then its shorter side is widened about its centre to the
    longer one, so that a square frame is filled. With nothing to hold it is the square of
    half-width ``margin`` (at least 1) about the origin.

    Args:
        positions: ``(N, 2)`` robot positions (N may be 0).
        polygons: obstacle vertex arrays, each ``(M, 2)``.
        margin: world units of free space around the content, >= 0.

    Returns:
        ``(xmin, xmax, ymin, ymax)`` as floats, with ``xmax - xmin == ymax - ymin > 0``.
    """
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
    parts = [np.asarray(positions, dtype=np.float64).reshape(-1, 2)]
    parts += [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polygons]
    points = np.concatenate(parts, axis=0)
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) == 0:
        half = max(margin, 1.0)
        return (-half, half, -half, half)
    lo = points.min(axis=0) - margin
    hi = points.max(axis=0) + margin
    centre = 0.5 * (lo + hi)
    # A positive half-width even for one robot with margin 0, so the box is never empty.
    half = max(0.5 * float(np.max(hi - lo)), 0.5)
    return (
        float(centre[0] - half),
        float(centre[0] + half),
        float(centre[1] - half),
        float(centre[1] + half),
    )


# ---- numpy stamping ------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _disc_offsets(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixel offsets (dx, dy) of a filled disc of the given pixel radius."""
    r = math.ceil(radius)
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    inside = dx * dx + dy * dy <= radius * radius
    return dx[inside].astype(np.intp), dy[inside].astype(np.intp)


def _paint(image: np.ndarray, px: np.ndarray, py: np.ndarray, colors: np.ndarray) -> None:
    """Set pixels (px[k], py[k]) to ``colors`` (``(3,)``, or ``(K, 3)`` one per pixel).

    Out-of-frame pixels are dropped. Writes through one flat index, which numpy handles
    faster than a pair of row/column index arrays.
    """
    if len(px) == 0:
        return
    height, width = image.shape[:2]
    # Usually every pixel is in the frame: four reductions then spare the masking copies.
    if px.min() < 0 or px.max() >= width or py.min() < 0 or py.max() >= height:
        keep = (px >= 0) & (px < width) & (py >= 0) & (py < height)
        px, py = px[keep], py[keep]
        if colors.ndim > 1:
            colors = colors[keep]
    # A view only for a C-contiguous image; render_frame always makes a fresh one.
    assert image.flags.c_contiguous
    image.reshape(-1, 3)[py * width + px] = colors


def _stamp(
    image: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    offsets: tuple[np.ndarray, np.ndarray],
    colors: np.ndarray,
) -> None:
    """Paint ``offsets`` around each integer pixel (x[k], y[k]) with colour ``colors[k]``.

    ``colors`` is ``(3,)`` (one colour) or ``(K, 3)``. Out-of-frame pixels are dropped.
    Processed in batches so that the index arrays stay bounded whatever K and the stamp size.
    """
    dx, dy = offsets
    per_item = max(len(dx), 1)
    batch = max(_STAMP_BATCH_PIXELS // per_item, 1)
    for start in range(0, len(x), batch):
        stop = start + batch
        px = (x[start:stop, None] + dx[None, :]).ravel()
        py = (y[start:stop, None] + dy[None, :]).ravel()
        if colors.ndim == 1:
            _paint(image, px, py, colors)
        else:
            _paint(image, px, py, np.repeat(colors[start:stop], len(dx), axis=0))


def _draw_segments(
    image: np.ndarray, a: np.ndarray, b: np.ndarray, color: np.ndarray, thickness: int = 1
) -> None:
    """Draw segments ``thickness`` px wide from finite pixel points ``a[k]`` to ``b[k]``.

    Every segment is sampled at the same number of points, enough for the longest one to
    leave no gap (lattice links all have about the same length, so little is wasted).
    """
    if len(a) == 0:
        return
    height, width = image.shape[:2]
    # Clamp far-off endpoints so a segment far outside the frame cannot demand huge samples.
    limit = 4.0 * (width + height)
    a = np.clip(a, -limit, limit)
    b = np.clip(b, -limit, limit)
    length = float(np.max(np.abs(b - a).max(axis=1)))
    n_samples = math.ceil(length) + 1
    t = np.linspace(0.0, 1.0, n_samples)
    # A square pen of side ``thickness``: enough for the thin lines drawn here.
    pen_y, pen_x = np.mgrid[0:thickness, 0:thickness]
    pen_x, pen_y = pen_x.ravel(), pen_y.ravel()
    batch = max(_STAMP_BATCH_PIXELS // (n_samples * len(pen_x)), 1)
    for start in range(0, len(a), batch):
        sa, sb = a[start : start + batch], b[start : start + batch]
        px = np.floor(sa[:, None, 0] + t * (sb - sa)[:, None, 0]).astype(np.intp).ravel()
        py = np.floor(sa[:, None, 1] + t * (sb - sa)[:, None, 1]).astype(np.intp).ravel()
        if thickness > 1:
            px = (px[:, None] + pen_x).ravel()
            py = (py[:, None] + pen_y).ravel()
        _paint(image, px, py, color)


def _link_pairs(positions: np.ndarray, d_u: float, tolerance: float) -> np.ndarray:
    """Index pairs ``(P, 2)`` of robots at distance within ``d_u·(1 ± tolerance)``."""
    if len(positions) < 2:
        return np.empty((0, 2), dtype=np.intp)
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions).query_pairs(r=d_u * (1.0 + tolerance), output_type="ndarray")
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    dist = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    return pairs[dist >= d_u * (1.0 - tolerance)]


def _goal_line_dashes(
    transform: _Transform, goal: np.ndarray, offset: float, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel endpoints of the dashes of the line ``p·G = offset`` that cross the frame."""
    corners = transform.to_world(np.array([[0.0, 0.0], [width, height]], dtype=np.float64))
    centre = corners.mean(axis=0)
    reach = 0.5 * float(np.linalg.norm(corners[1] - corners[0]))  # half-diagonal (world)
    along = np.array([-goal[1], goal[0]])
    foot = centre + (offset - float(centre @ goal)) * goal  # nearest line point to centre
    if float(np.linalg.norm(foot - centre)) > reach:
        return np.empty((0, 2)), np.empty((0, 2))
    dash_px, gap_px = 8.0, 6.0  # constant on screen whatever the world scale
    period = (dash_px + gap_px) / transform.scale
    start = np.arange(-reach, reach, period)
    a = foot + start[:, None] * along
    b = foot + (start + dash_px / transform.scale)[:, None] * along
    return transform(a), transform(b)


@functools.lru_cache(maxsize=1)
def _font() -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    from PIL import ImageFont

    return ImageFont.load_default()


def _validate(spec: RenderSpec) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    positions = np.asarray(spec.positions, dtype=np.float64)
    if positions.size == 0:
        positions = positions.reshape(0, 2)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {positions.shape}")
    labels = None
    if spec.colors is not None:
        labels = np.asarray(spec.colors)
        if labels.shape != (len(positions),) or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(
                f"colors must be an integer array of shape ({len(positions)},), "
                f"got {labels.dtype} {labels.shape}"
            )
    goal = np.asarray(spec.goal_dir, dtype=np.float64)
    if goal.shape != (2,):
        raise ValueError(f"goal_dir must have shape (2,), got {goal.shape}")
    if spec.goal_point is not None:
        point = np.asarray(spec.goal_point, dtype=np.float64)
        if point.shape != (2,) or not np.isfinite(point).all():
            raise ValueError(f"goal_point must be two finite numbers, got {spec.goal_point!r}")
    if not (math.isfinite(spec.d_u) and spec.d_u > 0):
        raise ValueError(f"d_u must be a finite number > 0, got {spec.d_u!r}")
    if not (math.isfinite(spec.link_tolerance) and 0 <= spec.link_tolerance < 1):
        raise ValueError(f"link_tolerance must be in [0, 1), got {spec.link_tolerance!r}")
    return positions, labels, goal


def render_frame(spec: RenderSpec, size: tuple[int, int] = (640, 640)) -> np.ndarray:
    """Draw one frame of the world described by ``spec``.

    Robots are filled discs of radius 0.15·d_u (at least 2 px) in their label colour, links
    thin lines between robots at about d_u, obstacles filled grey polygons, the goal line
    dashed, the light source (``spec.goal_point``) a star, or an arrow on the frame's edge
    toward it when it lies outside, the goal axis an arrow in the top-right corner, the
    caption top-left. The world area ``spec.bounds`` is fitted into the frame inside a
    margin of 5 % of the frame's shorter side, aspect ratio kept, world y pointing up.
    Non-finite positions are skipped. The same spec always gives the same frame.

    Args:
        spec: what to draw.
        size: ``(width, height)`` in pixels, as PIL and pygame order it; each >= 16.

    Returns:
        An ``(height, width, 3)`` ``uint8`` RGB array.
    """
    width, height = (int(s) for s in size)
    if width < 16 or height < 16:
        raise ValueError(f"size must be (width, height) with both >= 16, got {size!r}")
    positions, labels, goal = _validate(spec)
    margin = max(2, round(0.05 * min(width, height)))
    transform = _make_transform(spec.bounds, width, height, margin)
    finite = np.isfinite(positions).all(axis=1)
    # PIL layer: obstacles and the sensing circle (a handful of shapes).
    image = _background(spec, positions, finite, transform, width, height)
    # numpy layer: goal line, links, robots (vectorised over robots and links).
    goal_norm = float(np.linalg.norm(goal))
    unit_goal = goal / goal_norm if math.isfinite(goal_norm) and goal_norm > 0 else None
    if unit_goal is not None and spec.goal_offset is not None and math.isfinite(spec.goal_offset):
        a, b = _goal_line_dashes(transform, unit_goal, float(spec.goal_offset), width, height)
        _draw_segments(image, a, b, np.array(GOAL_COLOR, dtype=np.uint8), thickness=2)
    _draw_swarm(
        image, spec, positions[finite], None if labels is None else labels[finite], transform
    )
    # Overlays: light source, goal arrow with label, caption. Drawn by PIL on small crops
    # only, so no full-frame conversion is needed.
    if spec.goal_point is not None:
        _draw_light_source(image, transform(np.asarray(spec.goal_point, dtype=np.float64)))
    font = _font()
    if unit_goal is not None:
        _draw_goal_arrow(image, font, unit_goal)
    if spec.caption:
        _draw_caption(image, font, spec.caption)
    return image


def _background(
    spec: RenderSpec,
    positions: np.ndarray,
    finite: np.ndarray,
    transform: _Transform,
    width: int,
    height: int,
) -> np.ndarray:
    """A new frame with the obstacles (filled polygons) and the sensing circle of robot 0
    drawn by PIL; a plain background array when there is neither."""
    from PIL import Image, ImageDraw

    outlines = []
    for polygon in spec.polygons:
        vertices = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
        if len(vertices) >= 3 and np.isfinite(vertices).all():
            outlines.append(transform(vertices).ravel().tolist())
    circle = None
    if spec.sensing_radius is not None and len(positions) > 0 and finite[0]:
        cx, cy = transform(positions[0])
        r = spec.sensing_radius * transform.scale
        if math.isfinite(r) and r > 0:
            circle = (cx - r, cy - r, cx + r, cy + r)
    if not outlines and circle is None:
        # Nothing for PIL to draw: skip a full-frame PIL -> numpy conversion.
        image = np.empty((height, width, 3), dtype=np.uint8)
        image[...] = BACKGROUND
        return image
    canvas = Image.new("RGB", (width, height), BACKGROUND)
    draw = ImageDraw.Draw(canvas)
    for outline in outlines:
        draw.polygon(outline, fill=OBSTACLE_COLOR, outline=OBSTACLE_OUTLINE)
    if circle is not None:
        draw.ellipse(circle, outline=SENSING_COLOR, width=1)
    return np.array(canvas)


def _draw_swarm(
    image: np.ndarray,
    spec: RenderSpec,
    drawn: np.ndarray,
    labels: np.ndarray | None,
    transform: _Transform,
) -> None:
    """The lattice links, then the robots as discs in their label colours (``drawn``: the
    finite positions, ``labels`` theirs)."""
    height, width = image.shape[:2]
    pixels = transform(drawn)
    pairs = _link_pairs(drawn, spec.d_u, spec.link_tolerance)
    _draw_segments(
        image, pixels[pairs[:, 0]], pixels[pairs[:, 1]], np.array(LINK_COLOR, dtype=np.uint8)
    )
    if len(drawn) == 0:
        return
    radius = max(2.0, 0.15 * spec.d_u * transform.scale)
    # Cap the disc at the frame size: beyond it a bigger stamp only costs memory.
    radius = min(radius, float(max(width, height)))
    if labels is None:
        colors = np.array(ROBOT_COLOR, dtype=np.uint8)
    else:
        colors = PALETTE[np.mod(labels, len(PALETTE))]
    # Pixels far outside the frame: clip before the int cast so it cannot overflow.
    clipped = np.clip(pixels, -2.0 * radius - 1, max(width, height) + 2.0 * radius + 1)
    ix = np.floor(clipped[:, 0]).astype(np.intp)
    iy = np.floor(clipped[:, 1]).astype(np.intp)
    _stamp(image, ix, iy, _disc_offsets(radius), colors)


def _draw_on_crop(image: np.ndarray, box: tuple[int, int, int, int], paint: Any) -> None:
    """Run ``paint(draw, x0, y0)`` on a PIL copy of ``image[y0:y1, x0:x1]``, write it back."""
    from PIL import Image, ImageDraw

    height, width = image.shape[:2]
    x0, y0 = max(0, box[0]), max(0, box[1])
    x1, y1 = min(width, box[2]), min(height, box[3])
    if x1 <= x0 or y1 <= y0:
        return
    crop = Image.fromarray(image[y0:y1, x0:x1])
    paint(ImageDraw.Draw(crop), x0, y0)
    image[y0:y1, x0:x1] = np.asarray(crop)


def _draw_caption(image: np.ndarray, font: Any, caption: str) -> None:
    """The caption top-left on a background box, so it stays legible over robots."""
    from PIL import Image, ImageDraw

    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    left, top, right, bottom = measure.multiline_textbbox((4, 4), caption, font=font)

    def paint(draw: Any, x0: int, y0: int) -> None:
        draw.rectangle(
            (left - 2 - x0, top - 2 - y0, right + 2 - x0, bottom + 2 - y0), fill=BACKGROUND
        )
        draw.multiline_text((4 - x0, 4 - y0), caption, fill=TEXT_COLOR, font=font)

    _draw_on_crop(image, (0, 0, math.ceil(right) + 3, math.ceil(bottom) + 3), paint)


def _star(centre: np.ndarray, outer: float) -> list[float]:
    """The vertices of a five-pointed star about pixel ``centre``, one point up, flat."""
    k = np.arange(10)
    radius = np.where(k % 2 == 0, outer, 0.45 * outer)
    angle = -0.5 * np.pi + k * (np.pi / 5)
    pts = np.column_stack([centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle)])
    return pts.ravel().tolist()


def _draw_light_source(image: np.ndarray, pixel: np.ndarray) -> None:
    """The light source at continuous ``pixel`` (x, y): a star when it lies in the frame;
    otherwise an arrow just inside the frame's edge, on the line from the frame's centre to
    the source, pointing at it."""
    height, width = image.shape[:2]
    size = max(6.0, 0.025 * min(width, height))
    inset = size + 2.0
    inside = inset <= pixel[0] <= width - inset and inset <= pixel[1] <= height - inset
    if inside:
        verts = _star(pixel, size)

        def paint(draw: Any, x0: int, y0: int) -> None:
            shifted = [v - (x0 if k % 2 == 0 else y0) for k, v in enumerate(verts)]
            draw.polygon(shifted, fill=LIGHT_COLOR, outline=LIGHT_OUTLINE)

        box = (
            math.floor(pixel[0] - size - 1),
            math.floor(pixel[1] - size - 1),
            math.ceil(pixel[0] + size + 2),
            math.ceil(pixel[1] + size + 2),
        )
        _draw_on_crop(image, box, paint)
        return
    centre = np.array([0.5 * width, 0.5 * height])
    d = pixel - centre
    norm = float(np.hypot(d[0], d[1]))
    if not math.isfinite(norm) or norm == 0.0:
        return
    d = d / norm
    # Where the ray from the centre leaves the frame shrunk by ``inset``: the arrow's tip.
    half = np.array([0.5 * width - inset, 0.5 * height - inset])
    with np.errstate(divide="ignore"):
        reach = float(np.min(np.where(d != 0, half / np.abs(d), np.inf)))
    tip = centre + reach * d
    length = 2.5 * size
    n = np.array([-d[1], d[0]])
    base = tip - 0.6 * length * d
    tail = tip - length * d
    head = [*tip, *(base + 0.45 * length * n), *(base - 0.45 * length * n)]
    lo = np.minimum.reduce([tip, tail, base + 0.45 * length * n, base - 0.45 * length * n])
    hi = np.maximum.reduce([tip, tail, base + 0.45 * length * n, base - 0.45 * length * n])
    box = (math.floor(lo[0]) - 2, math.floor(lo[1]) - 2, math.ceil(hi[0]) + 3, math.ceil(hi[1]) + 3)
    line_width = max(2, round(size / 3))

    def paint_arrow(draw: Any, x0: int, y0: int) -> None:
        shift = [x0, y0]
        draw.line(
            (tail[0] - x0, tail[1] - y0, base[0] - x0, base[1] - y0),
            fill=LIGHT_OUTLINE,
            width=line_width,
        )
        draw.polygon(
            [v - shift[k % 2] for k, v in enumerate(head)], fill=LIGHT_COLOR, outline=LIGHT_OUTLINE
        )

    _draw_on_crop(image, box, paint_arrow)


def _draw_goal_arrow(image: np.ndarray, font: Any, goal: np.ndarray) -> None:
    """An arrow along the unit vector ``goal`` in the top-right corner, "goal" below it."""
    height, width = image.shape[:2]
    length = max(12.0, 0.08 * min(width, height))
    cx = width - 6.0 - 0.5 * length
    cy = 6.0 + 0.5 * length
    # Pixel y points down, world y up.
    d = np.array([goal[0], -goal[1]])
    n = np.array([-d[1], d[0]])
    tail = np.array([cx, cy]) - 0.5 * length * d
    tip = np.array([cx, cy]) + 0.5 * length * d
    head = 0.35 * length
    base = tip - head * d
    line_width = max(1, round(length / 16))
    label_left, _label_top, label_right, label_bottom = font.getbbox("goal")
    label_w = label_right - label_left
    label_x = cx - 0.5 * label_w
    label_y = cy + 0.5 * length + 2
    half = max(0.5 * length, 0.5 * label_w) + 3
    box = (
        math.floor(cx - half),
        0,
        math.ceil(cx + half),
        math.ceil(label_y + label_bottom + 3),
    )

    def paint(draw: Any, x0: int, y0: int) -> None:
        shift = np.array([x0, y0], dtype=np.float64)
        t, b, p = tail - shift, base - shift, tip - shift
        draw.line((*t, *b), fill=GOAL_COLOR, width=line_width)
        draw.polygon((*p, *(b + 0.5 * head * n), *(b - 0.5 * head * n)), fill=GOAL_COLOR)
        draw.text((label_x - x0, label_y - y0), "goal", fill=TEXT_COLOR, font=font)

    _draw_on_crop(image, box, paint)


# ---- legend --------------------------------------------------------------------------------
Legend = Sequence[tuple[str, tuple[int, int, int]]]
"""Legend entries: (name, RGB colour) pairs, in the order they are shown."""


def palette_legend(names: Sequence[str]) -> list[tuple[str, tuple[int, int, int]]]:
    """The legend of labels ``0 .. len(names) - 1`` as :func:`render_frame` colours them.

    ``names[k]`` names label ``k`` (e.g. a policy's behaviour codes); the colour is
    ``PALETTE[k % len(PALETTE)]``, the one a robot labelled ``k`` is drawn in.
    """
    rgb = [(int(r), int(g), int(b)) for r, g, b in PALETTE.tolist()]
    return [(str(name), rgb[k % len(rgb)]) for k, name in enumerate(names)]


def legend_strip(width: int, entries: Legend, title: str = "") -> np.ndarray:
    """A ``(h, width, 3)`` ``uint8`` strip showing ``title`` then a disc and name per entry.

    The items are laid out left to right and wrap onto further rows when the width is
    used up, so nothing is lost on a narrow frame; an item wider than the strip is cut at
    its right edge. The text size grows with ``width`` (13 px at 640 px) so that the legend
    stays readable in a GIF viewed at its own size. Stack it under frames of that width with
    :func:`add_legend`.
    """
    from PIL import Image, ImageDraw, ImageFont

    width = int(width)
    if width < 16:
        raise ValueError(f"width must be >= 16, got {width!r}")
    colours: list[tuple[int, ...]] = []
    for name, colour in entries:
        values = np.asarray(colour)
        if not (
            values.shape == (3,)
            and np.issubdtype(values.dtype, np.integer)
            and ((values >= 0) & (values <= 255)).all()
        ):
            raise ValueError(f"legend colour of {name!r} must be 3 ints in 0..255, got {colour!r}")
        colours.append(tuple(int(c) for c in values))
    font = ImageFont.load_default(size=max(10, round(width / 48)))
    _, top, _, bottom = (math.ceil(v) for v in font.getbbox("Hgy"))
    text_h = bottom - top
    pad = max(4, text_h // 2)
    disc = text_h  # the swatch diameter: as tall as the text
    gap = 2 * pad  # between items
    # Items as (text, swatch colour or None for the title, width in pixels).
    items: list[tuple[str, tuple[int, ...] | None, int]] = []
    if title:
        items.append((title, None, math.ceil(font.getlength(title))))
    for (name, _), swatch in zip(entries, colours):
        items.append((name, swatch, disc + pad // 2 + math.ceil(font.getlength(name))))
    rows: list[list[tuple[str, tuple[int, ...] | None, int]]] = [[]]
    used = pad
    for item in items:
        if rows[-1] and used + item[2] + pad > width:
            rows.append([])
            used = pad
        rows[-1].append(item)
        used += item[2] + gap
    row_h = text_h + pad
    strip = Image.new("RGB", (width, len(rows) * row_h + pad), BACKGROUND)
    draw = ImageDraw.Draw(strip)
    draw.line((0, 0, width, 0), fill=OBSTACLE_OUTLINE, width=1)  # sets it off from the frame
    for r, row in enumerate(rows):
        x, y = pad, pad + r * row_h
        for text, fill, item_w in row:
            if fill is not None:
                draw.ellipse((x, y, x + disc, y + disc), fill=fill)
                draw.text((x + disc + pad // 2, y - top), text, fill=TEXT_COLOR, font=font)
            else:
                draw.text((x, y - top), text, fill=TEXT_COLOR, font=font)
            x += item_w + gap
    return np.asarray(strip, dtype=np.uint8).copy()


def add_legend(frame: np.ndarray, strip: np.ndarray) -> np.ndarray:
    """``frame`` with ``strip`` (from :func:`legend_strip`, of the frame's width) below it.

    The legend goes under the picture, not over it, so that it never hides a robot.
    """
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(
            f"frame must be a uint8 array of shape (H, W, 3), got {frame.dtype} {frame.shape}"
        )
    if strip.ndim != 3 or strip.shape[1:] != frame.shape[1:]:
        raise ValueError(
            f"legend strip of shape {strip.shape} does not fit a frame of shape {frame.shape}"
        )
    return np.concatenate([frame, strip], axis=0)


# ---- human window --------------------------------------------------------------------------
class HumanViewer:
    """A pygame window showing frames; created lazily on the first :meth:`show`.

    pygame is imported only then, so constructing a viewer costs nothing and needs no
    display. Closing the window (its close button) stops showing: later ``show`` calls do
    nothing, rather than reopening a window the user just shut. :meth:`close` is safe to call
    any number of times. Usable as a context manager.

    Args:
        size: ``(width, height)`` of the window in pixels; frames of another size are scaled.
        fps: frames per second to throttle :meth:`show` to; None shows as fast as called.
        title: the window caption.
    """

    def __init__(
        self,
        size: tuple[int, int] = (640, 640),
        fps: float | None = 10,
        title: str = "swarm_env flocking_v0",
    ) -> None:
        width, height = (int(s) for s in size)
        if width < 1 or height < 1:
            raise ValueError(f"size must be (width, height) with both >= 1, got {size!r}")
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a finite number > 0 or None, got {fps!r}")
        self.size = (width, height)
        self.fps = fps
        self.title = title
        self._pygame: Any = None
        self._screen: Any = None
        self._clock: Any = None
        self.user_closed = False

    @property
    def is_open(self) -> bool:
        """Whether the window currently exists."""
        return self._screen is not None

    def show(self, frame: np.ndarray) -> None:
        """Blit an ``(H, W, 3)`` ``uint8`` frame, pump the window's events, throttle to fps."""
        if self.user_closed:
            return
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame must have shape (H, W, 3), got {frame.shape}")
        if self._screen is None:
            # pygame prints a banner on import unless told not to; a user's setting wins.
            os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
            import pygame

            self._pygame = pygame
            pygame.display.init()
            pygame.display.set_caption(self.title)
            self._screen = pygame.display.set_mode(self.size)
            self._clock = pygame.time.Clock()
        pygame = self._pygame
        surface = pygame.image.frombuffer(frame.tobytes(), (frame.shape[1], frame.shape[0]), "RGB")
        if surface.get_size() != self.size:
            surface = pygame.transform.scale(surface, self.size)
        self._screen.blit(surface, (0, 0))
        # Pumping events keeps the OS from marking the window as not responding.
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                self.close()
                self.user_closed = True
                return
        pygame.display.flip()
        if self.fps is not None:
            self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window if it is open; safe to call twice."""
        if self._screen is None:
            return
        self._pygame.display.quit()
        self._screen = None
        self._clock = None

    def __enter__(self) -> HumanViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- video / GIF ---------------------------------------------------------------------------
def _checked_frames(first: np.ndarray, rest: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
    """Yield frames as contiguous uint8 ``(H, W, 3)`` arrays, all of the first one's shape."""
    shape = None
    for index, raw in enumerate(_chain(first, rest)):
        frame = np.asarray(raw)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(
                f"frame {index} must be a uint8 array of shape (H, W, 3), "
                f"got {frame.dtype} {frame.shape}"
            )
        if shape is None:
            shape = frame.shape
        elif frame.shape != shape:
            raise ValueError(f"frame {index} has shape {frame.shape}, the first had {shape}")
        yield np.ascontiguousarray(frame)


def _chain(first: np.ndarray, rest: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
    yield first
    yield from rest


def save_video(
    frames: Sequence[np.ndarray] | Iterable[np.ndarray], path: str | Path, fps: int = 10
) -> Path:
    """Write RGB frames to a GIF or MP4 file chosen by the suffix of ``path``.

    ``.gif`` goes through imageio's pillow plugin and loops forever; note that Pillow merges
    identical consecutive frames into one longer frame. ``.mp4`` goes through imageio-ffmpeg
    with libx264 and yuv420p (playable everywhere); frames of odd width or height are padded
    by one background-coloured row/column, since yuv420p needs even sizes. Frames may be
    any iterable (e.g. a generator) and are consumed once; parent directories are created.

    Args:
        frames: ``(H, W, 3)`` ``uint8`` frames, all of one shape, at least one.
        path: the output file; its suffix (case-insensitive) must be one of
            :data:`VIDEO_SUFFIXES`.
        fps: frames per second, > 0.

    Returns:
        ``path`` as a ``Path``.

    Raises:
        ValueError: on another suffix, no frames, a bad frame, or fps <= 0.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"unsupported video suffix {path.suffix!r} for {str(path)!r}; "
            f"allowed: {', '.join(VIDEO_SUFFIXES)}"
        )
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    iterator = iter(frames)
    first = next(iterator, None)
    if first is None:
        raise ValueError("save_video needs at least one frame, got none")
    checked = _checked_frames(first, iterator)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        _write_gif(checked, path, fps)
    else:
        _write_mp4(checked, path, fps)
    return path


def _write_gif(frames: Iterator[np.ndarray], path: Path, fps: float) -> None:
    import imageio.v3 as iio

    with iio.imopen(path, "w", plugin="pillow", extension=".gif") as opened:
        writer: Any = opened  # the pillow plugin's write takes pillow's GIF options
        for frame in frames:
            # duration is per frame in ms; loop=0 means loop forever.
            writer.write(frame, is_batch=False, duration=1000.0 / fps, loop=0)


def _write_mp4(frames: Iterator[np.ndarray], path: Path, fps: float) -> None:
    import imageio_ffmpeg

    writer = None
    try:
        for frame in frames:
            height, width = frame.shape[:2]
            pad_h, pad_w = height % 2, width % 2
            if pad_h or pad_w:
                padded = np.empty((height + pad_h, width + pad_w, 3), dtype=np.uint8)
                padded[...] = BACKGROUND
                padded[:height, :width] = frame
                frame = padded
            if writer is None:
                writer = imageio_ffmpeg.write_frames(
                    str(path),
                    (frame.shape[1], frame.shape[0]),
                    fps=fps,
                    codec="libx264",
                    pix_fmt_out="yuv420p",
                    # We pad to even sizes ourselves; 1 stops imageio-ffmpeg resizing to 16s.
                    macro_block_size=1,
                )
                writer.send(None)  # start the generator
            writer.send(frame.tobytes())
    finally:
        if writer is not None:
            writer.close()


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, save (creating parent folders) and close a matplotlib figure; its path."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
