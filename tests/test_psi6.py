"""The ψ6 family of swarm_env.metrics: psi6_local (= hexatic_order), psi6_six_nearest and the
global |<ψ6>|, with known answers on hand-made swarms (issue 22, item 6)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from swarm_env import flocking_v0
from swarm_env import metrics as m
from swarm_env.episode import EpisodeRecord, run_episode

SQRT3 = math.sqrt(3.0)


def hexagon(radius: int = 5, d_u: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A perfect hexagonal patch of 3·r·(r+1) + 1 robots (91 for r = 5) and its ring index
    (0 at the centre, r on the edge)."""
    grid = np.meshgrid(np.arange(-radius, radius + 1), np.arange(-radius, radius + 1))
    a, b = grid[0].ravel(), grid[1].ravel()
    keep = (np.abs(a) <= radius) & (np.abs(b) <= radius) & (np.abs(a + b) <= radius)
    a, b = a[keep], b[keep]
    pos = np.column_stack([a + 0.5 * b, b * SQRT3 / 2]) * d_u
    ring = np.maximum.reduce([np.abs(a), np.abs(b), np.abs(a + b)])
    return pos, ring


def rotate(pos: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return pos @ np.array([[c, -s], [s, c]]).T


def square(n: int) -> np.ndarray:
    x, y = np.meshgrid(np.arange(float(n)), np.arange(float(n)))
    return np.column_stack([x.ravel(), y.ravel()])


@pytest.mark.parametrize("angle", [0.0, 0.1, math.pi / 6, 1.0, 2.5])
def test_perfect_hexagon_scores_one_inside_and_its_global_order_ignores_rotation(
    angle: float,
) -> None:
    pos, ring = hexagon(5)
    pos = rotate(pos, angle) + np.array([3.0, -7.0])
    assert len(pos) == 91 and np.count_nonzero(ring < 5) == 61
    # Within 1.2 d_u every robot's bonds are lattice bonds: 1 everywhere, edges included.
    local = m.psi6_per_robot(pos, neighbors="radius")
    np.testing.assert_allclose(np.abs(local), 1.0, atol=1e-12)
    assert m.psi6_local(pos) == pytest.approx(1.0, abs=1e-12)
    # Six nearest: 1 inside; an edge robot has 4 bonds at d_u, 2 at √3 d_u 30° off: 1/3.
    near = m.psi6_per_robot(pos, neighbors="six_nearest")
    np.testing.assert_allclose(np.abs(near[ring < 5]), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(near[ring == 5]), 1 / 3, atol=1e-12)
    assert m.psi6_six_nearest(pos) == pytest.approx(71 / 91, abs=1e-12)
    # Global: the interior robots share one phase whatever the rotation...
    assert m.psi6_global_modulus(near[ring < 5]) == pytest.approx(1.0, abs=1e-12)
    # ... and the whole patch scores (61 + 30/3)/91 at every rotation: the edges' phases
    # agree with the interior's, their moduli are 1/3.
    assert m.psi6_global(pos) == pytest.approx(71 / 91, abs=1e-12)
    # The phase turns with the lattice: 6·angle.
    z = np.mean(near[ring < 5])
    assert np.angle(z * np.exp(-6j * angle)) == pytest.approx(0.0, abs=1e-9)


def test_psi6_local_is_hexatic_order() -> None:
    rng = np.random.default_rng(3)
    for n in (0, 1, 3, 40, 300):
        pos = rng.uniform(0, math.sqrt(max(n, 1)), (n, 2))
        for factor in (1.2, 1.5):
            a, b = m.psi6_local(pos, 1.0, factor), m.hexatic_order(pos, 1.0, factor)
            assert (math.isnan(a) and math.isnan(b)) or a == b
            # Per robot the modulus of the complex mean is |ψ6_i| to the last bits.
            np.testing.assert_allclose(
                np.abs(m.psi6_per_robot(pos, radius_factor=factor)),
                m.hexatic_per_robot(pos, radius_factor=factor),
                rtol=0,
                atol=1e-14,
            )


def test_square_lattice_interior_has_no_hexagonal_order() -> None:
    pos = square(10)
    inside = np.zeros((10, 10), dtype=bool)
    inside[1:-1, 1:-1] = True
    local = np.abs(m.psi6_per_robot(pos)).reshape(10, 10)
    np.testing.assert_allclose(local[inside], 0.0, atol=1e-12)
    # The six nearest: the 4 bonds at d_u cancel; 2 of the 4 tied diagonals (e^{6iθ} = ±i)
    # cancel or not by the tie order: 0 or 1/3, never more.
    near = np.abs(m.psi6_per_robot(pos, neighbors="six_nearest")).reshape(10, 10)[inside]
    assert np.all((np.abs(near) < 1e-12) | (np.abs(near - 1 / 3) < 1e-12))
    assert m.psi6_six_nearest(pos) < 0.2
    assert m.psi6_global(pos) < 0.05
    # Rotating the square lattice breaks the diagonal ties differently but keeps it low.
    assert m.psi6_six_nearest(rotate(pos, 0.3)) < 0.35


def test_random_gas_has_a_small_global_order() -> None:
    rng = np.random.default_rng(0)
    for n in (100, 1000):
        gas = rng.uniform(0, math.sqrt(n), (n, 2))
        assert m.psi6_global(gas) < 4 / math.sqrt(n)  # ~1/√N: phases at random
        assert 0.25 < m.psi6_six_nearest(gas) < 0.5  # a random local modulus


def test_two_lattice_grains_at_30_degrees_cancel_globally_not_locally() -> None:
    pos, ring = hexagon(4)
    inner = pos[ring < 4]
    grains = np.concatenate([inner, rotate(inner, math.pi / 6) + np.array([30.0, 0.0])])
    # Each grain is ordered locally; their phases differ by 6·30° = 180° and cancel.
    assert m.psi6_six_nearest(grains) == pytest.approx(m.psi6_six_nearest(inner), abs=1e-12)
    assert m.psi6_global(inner) == pytest.approx(m.psi6_six_nearest(inner), abs=1e-12)
    assert m.psi6_global(grains) == pytest.approx(0.0, abs=1e-9)


def test_undefined_cases_and_bad_inputs() -> None:
    for n in (0, 1, 2, 3):
        pos = np.arange(2.0 * n).reshape(n, 2)
        assert m.psi6_per_robot(pos, neighbors="six_nearest").shape == (n,)
        assert math.isnan(m.psi6_six_nearest(pos)) and math.isnan(m.psi6_global(pos))
    # Four robots: each has three others, enough.
    four = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, SQRT3 / 2], [0.5, -SQRT3 / 2]])
    assert np.isfinite(m.psi6_per_robot(four, neighbors="six_nearest")).all()
    # A robot at the very same point has no direction: left out, as in hexatic_order.
    twin = np.concatenate([hexagon(2)[0], [[0.0, 0.0]]])
    centre = int(np.flatnonzero((twin == 0).all(axis=1))[0])
    assert abs(m.psi6_per_robot(twin, neighbors="six_nearest")[centre]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="neighbors must be 'radius' or 'six_nearest'"):
        m.psi6_per_robot(four, neighbors="nearest")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="positions must be finite"):
        m.psi6_six_nearest(np.array([[0.0, math.nan]] * 4))


def test_invariant_under_translation_rotation_permutation() -> None:
    rng = np.random.default_rng(5)
    pos = hexagon(4)[0] + rng.normal(0, 0.08, (61, 2))
    ref = (m.psi6_six_nearest(pos), m.psi6_global(pos), m.psi6_local(pos))
    perm = rng.permutation(len(pos))
    moved = rotate(pos, 0.7)[perm] + [1e3, -2e3]
    got = (m.psi6_six_nearest(moved), m.psi6_global(moved), m.psi6_local(moved))
    np.testing.assert_allclose(got, ref, rtol=1e-9)


def test_six_nearest_is_vectorised_at_ten_thousand_robots() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 100, (10_000, 2))
    psi = m.psi6_per_robot(pos, neighbors="six_nearest")
    assert psi.shape == (10_000,) and np.isfinite(psi).all()


def test_summary_metrics_and_episode_records_carry_the_psi6_family() -> None:
    pos, _ = hexagon(5)
    s = m.summary(pos)
    assert s["psi6_local"] == s["hexatic_order"] == pytest.approx(1.0)
    assert s["psi6_six_nearest"] == m.psi6_six_nearest(pos)
    assert s["psi6_global"] == m.psi6_global(pos)
    env = flocking_v0.parallel_env(n_robots=30, scenario="open")
    env.reset(seed=0, options={"positions": pos[:30]})
    got = env.unwrapped.metrics()
    want = m.summary(pos[:30])
    for key in ("psi6_local", "psi6_six_nearest", "psi6_global"):
        assert got[key] == want[key]

    def zero(env: Any) -> Any:
        return lambda obs: {a: np.zeros(2) for a in obs}

    rec, _ = run_episode({"scenario": "open", "n_robots": 20, "max_cycles": 3}, 0, zero)
    assert len(rec.psi6_six_nearest) == len(rec.psi6_global) == len(rec.t) == 4
    assert rec.psi6_local == rec.hexatic_order
    summary = rec.summary()
    assert summary["final_psi6_local"] == summary["final_hexatic_order"]
    assert summary["final_psi6_six_nearest"] == rec.psi6_six_nearest[-1]
    assert summary["final_psi6_global"] == rec.psi6_global[-1]
    # A record built by hand from metrics without the ψ6 keys records NaN for them.
    bare = EpisodeRecord("open", 4, 3.5, 0, 0.1)
    metrics = {k: v for k, v in env.unwrapped.metrics().items() if not k.startswith("psi6")}
    bare.append(metrics, [])
    assert math.isnan(bare.psi6_global[0]) and math.isnan(bare.psi6_six_nearest[0])
