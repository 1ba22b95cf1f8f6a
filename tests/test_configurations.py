"""§4.3's objective (``baselines/lee_chong/configurations.py``): known answers of the site
rule, its choices, and the lattice it keeps (issue 22's hexagon test)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import LeeChongPolicy
from baselines.lee_chong.choices import ControllerChoices
from baselines.lee_chong.configurations import configuration_sites
from baselines.lee_chong.geometry import neighbor_frame
from swarm_env import flocking_v0, metrics

SQ3 = math.sqrt(3.0)


def hexagon(shells: int) -> np.ndarray:
    """A perfect hexagonal patch of side ``shells`` at spacing 1 (1 + 3s(s+1) robots)."""
    pts = [
        (q + 0.5 * r, r * SQ3 / 2)
        for q in range(-shells, shells + 1)
        for r in range(-shells, shells + 1)
        if abs(q + r) <= shells
    ]
    return np.array(pts)


def frame_of(points: list[complex]) -> object:
    z = np.array([points], dtype=np.complex128)
    return neighbor_frame(z, np.ones(z.shape, dtype=bool), np.array([1.0 + 0j]), 1e-9)


def sites(points: list[complex], gain: int = 1) -> object:
    return configuration_sites(frame_of(points), 1.0, 0.1, 1.6, gain)


def test_a_robot_inside_a_perfect_lattice_holds_its_place() -> None:
    ring = [complex(math.cos(a), math.sin(a)) for a in np.radians(np.arange(0, 360, 60) + 17)]
    s = sites(ring)
    assert s.ok[0] and s.current[0] == 6 and s.configurations[0] == 6
    assert abs(s.target[0]) < 1e-9  # ALGORITHM-1 with an adjacent pair: it stays


def test_a_robot_at_a_void_edge_moves_to_the_site_with_more_robots_at_du() -> None:
    # A vacancy c = 0.5 d_u ahead of r_i with four robots at d_u around it (at 0°, 60°,
    # 120° and 180° from c), all 1.1–1.5 d_u from r_i: r_i has none at d_u now, and c is
    # the apex of the lattice edge (0°, 60°) on r_i's side, so it moves toward c.
    corner = 0.5j
    patch = [corner + np.exp(1j * a) for a in np.radians([0.0, 60.0, 120.0, 180.0])]
    s = sites(patch)
    assert s.ok[0] and s.current[0] == 0 and s.configurations[0] == 4
    assert abs(s.target[0] - corner) < abs(corner)  # toward the site, not past it


def test_a_site_another_robot_is_nearer_to_is_not_claimed() -> None:
    # The same vacancy with a fifth robot 0.3 d_u from it: the site is not free, so r_i is
    # left to the other rules (no other pair of its robots is a free lattice edge).
    corner = 0.5j
    patch = [corner + np.exp(1j * a) for a in np.radians([0.0, 60.0, 120.0, 180.0])]
    s = sites([*patch, corner + 0.3j])
    assert not s.ok[0] or abs(s.target[0] - corner) > 0.3


def test_a_robot_does_not_leave_its_site_for_an_equal_one() -> None:
    # r_i at the apex of one triangle (2 robots at d_u); another free site with 2 robots
    # at d_u: it holds its own (gain 1), and with gain 0 it may still not move away.
    pair = [np.exp(1j * np.radians(-30.0)) * 1.0, np.exp(1j * np.radians(-90.0)) * 1.0]
    s = sites(pair, gain=1)
    assert s.ok[0] and abs(s.target[0]) < 1e-9


def test_no_pair_at_du_leaves_the_robot_to_the_other_rules() -> None:
    s = sites([0.6 + 0j, 0.6j])  # a pair 0.85 d_u apart: not a lattice edge
    assert not s.ok[0]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("objective", "hexagons"),
        ("site_tolerance", 0.5),
        ("site_tolerance", 0.0),
        ("site_reach", 0.0),
        ("site_gain", -1),
        ("site_gain", 1.5),
        ("separation", 1.2),
        ("separation", 0.0),
    ],
)
def test_bad_objective_choices_are_refused_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        ControllerChoices(**{field: value})


def interior_kept(angle_deg: float, seed: int, objective: str, steps: int = 600) -> float:
    """The fraction of a noisy 91-robot hexagon's interior robots (61) that have six robots
    at d_u after ``steps`` steps in the open field, the hexagon turned by ``angle_deg`` to G.

    G is one direction here (``goal="direction"``), so that "at any orientation to G" has a
    meaning; with the light source at a point the directions converge and squeeze a
    travelling patch (docs/controller.md §11 gives the figures)."""
    rng = np.random.default_rng(seed)
    base = hexagon(5)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    start = base @ np.array([[c, -s], [s, c]]).T + rng.normal(0.0, 0.05, base.shape)
    env = flocking_v0.parallel_env(
        scenario="open", n_robots=len(base), max_cycles=steps, goal="direction"
    )
    policy = LeeChongPolicy(env, objective=objective)
    obs, _ = env.reset(seed=seed, options={"positions": start + np.array([0.0, -4.0])})
    while env.agents:
        obs, *_ = env.step(policy(obs))
    interior = metrics.six_neighbor_count(base)
    assert interior == 61
    return metrics.six_neighbor_count(env.unwrapped.world.positions) / interior


@pytest.mark.parametrize("angle", [0.0, 10.0, 20.0, 30.0, 45.0])
def test_a_perfect_hexagon_keeps_its_interior_at_any_orientation_to_g(angle: float) -> None:
    # Issue 22's acceptance: a perfect hexagon of 91 robots at any orientation to G, with
    # 0.05 d_u noise, keeps at least 95 % of its interior six-neighbour robots over 600 steps.
    assert interior_kept(angle, seed=int(angle), objective="configurations") >= 0.95


def test_with_one_triangle_per_robot_a_turned_hexagon_falls_apart() -> None:
    # The contrast (issue 22, cause 4): with the old objective the hexagon turned by 30°
    # loses its interior, as the front robot falls back to p_v and its correction cascades.
    assert interior_kept(30.0, seed=30, objective="triangle") < 0.5
