"""The field's standard flocking metrics (Olfati-Saber 2006) on hand-made swarms with known
answers: deviation energy, relative connectivity, cohesion radius, velocity mismatch."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.sparse import coo_matrix

from swarm_env import flocking_v0
from swarm_env import metrics as m
from swarm_env.episode import run_episode
from swarm_env.registry import EPISODE_METRICS, episode_metrics
from training.evaluation.specs import builtin_policy

SQ3 = math.sqrt(3.0)


def hex_patch(rings: int, d_u: float = 1.0) -> np.ndarray:
    """A hexagonal patch of the triangular lattice at spacing d_u: a centre robot and
    ``rings`` rings around it, 3k² + 3k + 1 robots and 9k² + 3k links at d_u (k rings)."""
    a, b = np.meshgrid(np.arange(-rings, rings + 1), np.arange(-rings, rings + 1))
    a, b = a.ravel(), b.ravel()
    keep = np.abs(a + b) <= rings
    a, b = a[keep], b[keep]
    return d_u * np.column_stack([a + 0.5 * b, b * SQ3 / 2]).astype(float)


def line(n: int, d: float = 1.0) -> np.ndarray:
    return np.column_stack([d * np.arange(n, dtype=float), np.zeros(n)])


def rotate(pos: np.ndarray, theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return pos @ np.array([[c, -s], [s, c]]).T


# ---- deviation energy -------------------------------------------------------------------------
@pytest.mark.parametrize("d_u", [1.0, 2.5, 1e-3])
def test_a_perfect_hexagonal_patch_has_zero_deviation_energy_and_is_connected(d_u: float):
    pos = hex_patch(3, d_u)
    assert len(pos) == 37 and len(m.pair_distances_within(pos, 1.2 * d_u)[0]) == 9 * 9 + 9
    assert m.deviation_energy(pos, d_u) == pytest.approx(0.0, abs=1e-24)
    assert m.relative_connectivity(pos, 1.2 * d_u) == 1.0


def test_a_line_at_d_u_has_zero_deviation_energy_and_its_known_cohesion_radius():
    pos = line(9)
    assert m.deviation_energy(pos) == 0.0
    assert m.relative_connectivity(pos, 1.2) == 1.0
    assert m.cohesion_radius(pos) == pytest.approx(4.0)  # (n − 1)/2 · d_u


def test_the_sensing_radius_would_not_score_a_perfect_lattice_zero():
    # Why r = 1.2·d_u and not SB: within 3.5·d_u the pairs at √3, 2, √7 … d_u count as
    # deviations, so a perfect line scores Σ over k = 2, 3 of (k − 1)²: not 0.
    pos = line(9)
    links = {1: 8, 2: 7, 3: 6}  # pairs at k·d_u in a line of 9
    expected = 2 * (links[2] * 1 + links[3] * 4) / (2 * sum(links.values()) + 1)
    assert m.deviation_energy(pos, 1.0, 3.5) == pytest.approx(expected)
    assert m.deviation_energy(hex_patch(3), 1.0, 3.5) > 1.0


@pytest.mark.parametrize("scale", [0.9, 1.05, 1.15])
def test_a_scaled_lattice_has_the_analytic_deviation_energy(scale: float):
    # Every link has length s·d_u (within r = 1.2·d_u), so Ẽ = (s − 1)²·2m/(2m + 1).
    for pos, links in ((hex_patch(2, scale), 9 * 4 + 3 * 2), (line(11, scale), 10)):
        expected = (scale - 1) ** 2 * 2 * links / (2 * links + 1)
        assert m.deviation_energy(pos) == pytest.approx(expected, rel=1e-12)
        assert m.relative_connectivity(pos, 1.2) == 1.0


def test_a_lattice_scaled_beyond_the_interaction_range_has_no_links():
    pos = hex_patch(2, 1.25)
    assert math.isnan(m.deviation_energy(pos))  # no link: no lattice (the formula's 0/(0 + 1))
    assert m.relative_connectivity(pos, 1.2) == 0.0  # 19 components: rank 0
    # A wider range sees them again.
    assert m.deviation_energy(pos, 1.0, 1.3) == pytest.approx(0.25**2 * 84 / 85)


def test_a_pair_exactly_at_the_interaction_range_is_a_link():
    pos = np.array([[0.0, 0.0], [1.2, 0.0]])
    assert m.deviation_energy(pos) == pytest.approx(2 * 0.2**2 / 3)
    assert m.relative_connectivity(pos, 1.2) == 1.0


def test_a_quasi_lattice_within_delta_has_energy_below_delta_squared():
    # Olfati-Saber's bound: every link within ±δ·d_u of d_u gives Ẽ < δ².
    rng = np.random.default_rng(3)
    pos = hex_patch(4) + rng.uniform(-0.02, 0.02, size=(61, 2))
    _, _, dist = m.pair_distances_within(pos, 1.2)
    delta = float(np.max(np.abs(dist - 1.0)))
    assert 0 < m.deviation_energy(pos) < delta**2


# ---- relative connectivity --------------------------------------------------------------------
def test_two_separated_groups_have_connectivity_n_minus_2_over_n_minus_1():
    a = hex_patch(2)
    pos = np.vstack([a, line(6) + np.array([20.0, 0.0])])
    n = len(pos)
    assert m.relative_connectivity(pos, 1.2) == pytest.approx((n - 2) / (n - 1))
    assert m.deviation_energy(pos) == pytest.approx(0.0, abs=1e-24)
    three = np.vstack([pos, [[-30.0, 0.0]]])  # and an isolated robot
    assert m.relative_connectivity(three, 1.2) == pytest.approx((n + 1 - 3) / n)


@pytest.mark.parametrize("seed", range(8))
def test_connectivity_is_the_laplacians_rank_over_n_minus_1(seed: int):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 25))
    pos = rng.uniform(0.0, math.sqrt(n) * 1.3, size=(n, 2))
    r = float(rng.uniform(0.8, 2.0))
    i, j, _ = m.pair_distances_within(pos, r)
    adjacency = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).toarray()
    adjacency = adjacency + adjacency.T
    laplacian = np.diag(adjacency.sum(axis=1)) - adjacency
    rank = np.linalg.matrix_rank(laplacian)
    assert m.relative_connectivity(pos, r) == rank / (n - 1)


def test_single_robot_and_empty_swarms_give_the_documented_values():
    empty = np.zeros((0, 2))
    one = np.array([[3.0, -1.0]])
    assert math.isnan(m.deviation_energy(empty)) and math.isnan(m.deviation_energy(one))
    assert math.isnan(m.relative_connectivity(empty, 1.2))
    assert math.isnan(m.relative_connectivity(one, 1.2))
    assert math.isnan(m.cohesion_radius(empty)) and m.cohesion_radius(one) == 0.0
    assert math.isnan(m.velocity_mismatch(empty)) and m.velocity_mismatch(one) == 0.0
    s = m.summary(one)
    assert math.isnan(s["deviation_energy"]) and s["cohesion_radius"] == 0.0
    assert math.isnan(s["relative_connectivity"])
    assert math.isnan(m.summary(empty)["cohesion_radius"])


# ---- cohesion radius ---------------------------------------------------------------------------
def test_cohesion_radius_is_the_largest_distance_to_the_centroid():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert m.cohesion_radius(square) == pytest.approx(math.sqrt(2.0))
    # An outlier pulls the centroid: 5 robots at 0 and one at 6: centroid 1, radius 5.
    pos = np.array([[0.0, 0.0]] * 5 + [[6.0, 0.0]])
    assert m.cohesion_radius(pos) == pytest.approx(5.0)
    assert m.cohesion_radius(hex_patch(3)) == pytest.approx(3.0)  # the corners, 3 d_u out


# ---- invariance ---------------------------------------------------------------------------------
def test_the_standard_metrics_are_invariant_to_translation_rotation_and_permutation():
    rng = np.random.default_rng(7)
    pos = hex_patch(4) + rng.normal(0.0, 0.08, size=(61, 2))
    pos = np.vstack([pos, rng.uniform(8.0, 14.0, size=(15, 2))])  # and a loose group
    disp = rng.normal(0.0, 0.03, size=pos.shape) + np.array([0.05, 0.02])

    def measure(p: np.ndarray, d: np.ndarray) -> list[float]:
        return [
            m.deviation_energy(p),
            m.relative_connectivity(p, 1.2),
            m.cohesion_radius(p),
            m.velocity_mismatch(d, 0.1),
        ]

    base = measure(pos, disp)
    assert base[0] > 0 and 0 < base[1] < 1 and base[3] > 0
    perm = rng.permutation(len(pos))
    for theta, shift in ((0.0, (1e3, -2e3)), (1.1, (0.0, 0.0)), (2.7, (-40.0, 7.5))):
        moved = measure(rotate(pos, theta) + shift, rotate(disp, theta))
        assert moved == pytest.approx(base, rel=1e-9)
        assert moved[1] == base[1]  # a count of components: exact
    assert measure(pos[perm], disp[perm]) == pytest.approx(base, rel=1e-12)


# ---- velocity mismatch -------------------------------------------------------------------------
def test_velocity_mismatch_known_answers():
    n = 10
    alike = np.tile([0.07, -0.03], (n, 1))
    assert m.velocity_mismatch(alike, 0.1) == pytest.approx(0.0, abs=1e-24)
    opposed = np.array([[0.1, 0.0]] * 5 + [[-0.1, 0.0]] * 5)
    assert m.velocity_mismatch(opposed, 0.1) == pytest.approx(1.0)
    # Half still, half at top speed: deviations ±max_step/2, so 1/4.
    half = np.array([[0.0, 0.0]] * 5 + [[0.0, 0.1]] * 5)
    assert m.velocity_mismatch(half, 0.1) == pytest.approx(0.25)
    # A common velocity added to everyone changes nothing; the bound is 1.
    rng = np.random.default_rng(0)
    angle = rng.uniform(0, 2 * math.pi, 200)
    disp = 0.1 * rng.uniform(0, 1, 200)[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    v = m.velocity_mismatch(disp, 0.1)
    assert 0 < v <= 1
    assert m.velocity_mismatch(disp + np.array([0.3, -0.2]), 0.1) == pytest.approx(v, rel=1e-9)


# ---- validation ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: m.deviation_energy(hex_patch(1), 1.0, 0.0), "interaction_range"),
        (lambda: m.deviation_energy(hex_patch(1), -1.0), "d_u"),
        (lambda: m.relative_connectivity(hex_patch(1), math.nan), "interaction_range"),
        (lambda: m.cohesion_radius(np.zeros((3, 3))), "positions"),
        (lambda: m.velocity_mismatch(np.zeros((3, 2)), 0.0), "max_step"),
        (lambda: m.velocity_mismatch(np.zeros((3, 1))), "displacements"),
        (lambda: m.summary(hex_patch(1), interaction_range=-2.0), "interaction_range"),
    ],
)
def test_bad_inputs_raise_a_value_error_naming_the_parameter(call: Any, name: str):
    with pytest.raises(ValueError, match=name):
        call()


# ---- wiring: summary, env.metrics(), EpisodeRecord, the harness ---------------------------------
@pytest.mark.parametrize("interaction_range", [None, 1.1, 3.5])
def test_summary_values_are_bit_identical_to_their_functions(interaction_range: float | None):
    rng = np.random.default_rng(5)
    pos = hex_patch(5, 1.3) + rng.normal(0.0, 0.1, size=(91, 2))
    s = m.summary(pos, d_u=1.3, interaction_range=interaction_range)
    r = 1.2 * 1.3 if interaction_range is None else interaction_range
    assert s["deviation_energy"] == m.deviation_energy(pos, 1.3, interaction_range)
    assert s["relative_connectivity"] == m.relative_connectivity(pos, r)
    assert s["cohesion_radius"] == m.cohesion_radius(pos)
    assert s["deviation_energy"] > 0 and 0 < s["relative_connectivity"] <= 1


def test_env_metrics_report_the_standard_metrics_of_the_true_positions():
    pos = np.vstack([hex_patch(2, 2.0), line(4, 2.0) + np.array([30.0, 0.0])])
    env = flocking_v0.parallel_env(n_robots=len(pos), scenario="open", d_u=2.0, max_cycles=5)
    env.reset(seed=0, options={"positions": pos})
    out = env.unwrapped.metrics()
    assert out["deviation_energy"] == pytest.approx(0.0, abs=1e-24)
    assert out["relative_connectivity"] == pytest.approx((len(pos) - 2) / (len(pos) - 1))
    assert out["cohesion_radius"] == m.cohesion_radius(env.unwrapped.world.positions)


def test_episode_record_and_harness_carry_the_standard_metrics():
    env_kwargs = {"scenario": "open", "n_robots": 12, "max_cycles": 20}
    rec, _ = run_episode(env_kwargs, 2, builtin_policy("random"))
    keys = (
        "deviation_energy",
        "relative_connectivity",
        "cohesion_radius",
        "order_parameter",
        "velocity_mismatch",
    )
    for key in keys:
        assert len(getattr(rec, key)) == len(rec.t) == 21, key
    assert math.isnan(rec.order_parameter[0])  # the reset: nobody has moved
    assert rec.velocity_mismatch[0] == 0.0
    assert all(0.0 <= v <= 1.0 for v in rec.order_parameter[1:])
    # Random actions: the robots' steps differ, each at most max_step = 0.1.
    assert all(0.0 < v <= 1.0 for v in rec.velocity_mismatch[1:])
    s = rec.summary()
    q = rec.final_positions
    assert s["final_deviation_energy"] == rec.deviation_energy[-1] == m.deviation_energy(q)
    assert s["final_relative_connectivity"] == m.relative_connectivity(q, 1.2)
    assert s["final_cohesion_radius"] == m.cohesion_radius(q)
    assert s["final_order_parameter"] == rec.order_parameter[-1]
    assert s["final_velocity_mismatch"] == rec.velocity_mismatch[-1]
    scores = episode_metrics(rec)
    assert tuple(scores) == tuple(EPISODE_METRICS)
    assert scores["final_cohesion_radius"] == s["final_cohesion_radius"]
    assert scores["time_mean_deviation_energy"] == pytest.approx(np.mean(rec.deviation_energy[1:]))
    assert scores["time_mean_order_parameter"] == pytest.approx(np.mean(rec.order_parameter[1:]))
    assert scores["time_mean_velocity_mismatch"] == pytest.approx(
        np.mean(rec.velocity_mismatch[1:])
    )
    better = {spec.key: spec.better for spec in EPISODE_METRICS.values()}
    assert better["final_deviation_energy"] == "lower"
    assert better["final_relative_connectivity"] == "higher"
    assert better["time_mean_order_parameter"] == "higher"
    assert better["time_mean_velocity_mismatch"] == "lower"
    # A size, not a score: robots standing closer than d_u (the start) make it smaller.
    assert better["final_cohesion_radius"] == ""
