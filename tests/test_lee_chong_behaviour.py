"""Behaviour of the rule controller in the environment (paper §5, Figs. 7-9).

The policy acts only through the public env API; the analysis reads the true positions
(``inner(env).positions``) and ``swarm_env.metrics``. Long runs are marked ``slow``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from baselines.lee_chong import BEHAVIORS, PARTITION, UNIFICATION, LeeChongPolicy
from swarm_env import flocking_v0, metrics
from swarm_env.env import FlockingEnv
from swarm_env.scenarios import get_scenario


def make_env(**kwargs: Any) -> FlockingEnv:
    kwargs.setdefault("max_cycles", 5000)
    return flocking_v0.parallel_env(**kwargs)


def inner(env: FlockingEnv) -> FlockingEnv:
    """``env.unwrapped`` with its type (the true state is read only for analysis)."""
    unwrapped = env.unwrapped
    assert isinstance(unwrapped, FlockingEnv)
    return unwrapped


def run(
    env: FlockingEnv,
    steps: int,
    *,
    seed: int = 0,
    positions: np.ndarray | None = None,
    policy: LeeChongPolicy | None = None,
    every: int = 0,
) -> tuple[LeeChongPolicy, list[np.ndarray], np.ndarray]:
    """Run the controller; returns the policy, positions every ``every`` steps, and the
    per-step behaviour counts (steps, len(BEHAVIORS))."""
    options = None if positions is None else {"positions": positions}
    obs, _ = env.reset(seed=seed, options=options)
    pol = policy or LeeChongPolicy(env)
    trace, counts = [], []
    for t in range(1, steps + 1):
        obs, *_ = env.step(pol(obs))
        counts.append(np.bincount(pol.last_behavior, minlength=len(BEHAVIORS)))
        if every and t % every == 0:
            trace.append(inner(env).positions)
    return pol, trace, np.array(counts)


def triangle(rng: np.random.Generator) -> np.ndarray:
    """A random non-degenerate triangle (sides >= 0.4, angles >= 20°) near the origin."""
    while True:
        p = rng.uniform(-1.5, 1.5, (3, 2))
        sides = np.linalg.norm(p - p[[1, 2, 0]], axis=1)
        u, v = p[[1, 2, 0]] - p, p[[2, 0, 1]] - p
        cos = np.sum(u * v, axis=1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        if sides.min() > 0.4 and cos.max() < math.cos(math.radians(20)):
            return p


# ---- fast ------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_three_robots_form_equilateral_triangle_of_side_du(seed: int) -> None:
    env = make_env(scenario="open", n_robots=3)
    start = triangle(np.random.default_rng(seed))
    run(env, 400, seed=seed, positions=start)
    p = inner(env).positions
    sides = np.linalg.norm(p - p[[1, 2, 0]], axis=1)
    np.testing.assert_allclose(sides, 1.0, atol=0.02)
    # ... and it travelled toward the goal (G = +y in "open").
    assert (p - start)[:, 1].mean() > 10.0


def test_swarm_in_open_forms_lattice_stays_one_and_moves_steadily() -> None:
    env = make_env(scenario="open", n_robots=30)
    params = inner(env).params
    g = np.asarray(params.scenario.goal)
    pol, trace, _ = run(env, 450, every=50)
    counts = metrics.neighbors_at_du(trace[-1], params.d_u, params.du_tolerance)
    # A triangular lattice: most robots have several neighbours at d_u (a 30-robot patch
    # has many boundary robots; its perfect lattice averages about 4.2).
    assert np.mean(counts >= 3) >= 0.7
    assert counts.mean() >= 3.0
    assert metrics.link_length_error(trace[-1], params.d_u) < 0.08
    for pos in trace[2:]:
        assert metrics.n_components(pos, params.link_distance) == 1
    # Steady progress: equal advances over the last windows, near drift·max_step per step.
    centroid = np.array([pos @ g for pos in trace]).mean(axis=1)
    rates = np.diff(centroid[3:]) / 50
    expected = pol.choices.drift * params.max_step
    assert np.all(rates > 0.75 * expected) and np.all(rates < 1.05 * expected)
    assert rates.std() < 0.1 * expected


def test_robot_order_does_not_matter() -> None:
    env = make_env(scenario="fig7", n_robots=40)
    env.reset(seed=3)
    start = inner(env).positions
    # Start near the central obstacle so partition runs too.
    start = start + np.array([0.0, 5.0])
    perm = np.random.default_rng(0).permutation(len(start))
    _, a, counts_a = run(env, 120, positions=start, every=120)
    _, b, counts_b = run(
        make_env(scenario="fig7", n_robots=40), 120, positions=start[perm], every=120
    )
    np.testing.assert_allclose(b[-1], a[-1][perm], atol=1e-9)
    np.testing.assert_array_equal(counts_a, counts_b)
    assert counts_a[:, PARTITION].sum() > 0


@pytest.mark.parametrize(("scenario", "steps"), [("open", 200), ("fig7", 80)])
def test_rotating_and_translating_the_world_moves_the_motion_alike(
    scenario: str, steps: int
) -> None:
    angle, offset = 0.7, (13.0, -4.0)
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    base = get_scenario(scenario)
    env_a = make_env(scenario=base, n_robots=25)
    env_a.reset(seed=1)
    start = inner(env_a).positions + np.array([0.0, 6.0 if scenario == "fig7" else 0.0])
    _, a, _ = run(env_a, steps, positions=start, every=steps)
    env_b = make_env(scenario=base.transformed(angle, offset), n_robots=25)
    shift = np.asarray(offset)
    _, b, _ = run(env_b, steps, positions=start @ rot.T + shift, every=steps)
    np.testing.assert_allclose(b[-1], a[-1] @ rot.T + shift, atol=1e-4)
    assert np.linalg.norm(a[-1] - start, axis=1).mean() > 1.0  # it did move


def test_random_frames_give_the_same_motion_as_goal_frames() -> None:
    # No compass: each robot sees the world in its own random frame; the controller is
    # rotation-equivariant, so in the open the motion is the same.
    env_a = make_env(scenario="open", n_robots=20)
    env_a.reset(seed=4)
    start = inner(env_a).positions
    _, a, _ = run(env_a, 150, positions=start, every=150)
    env_b = make_env(scenario="open", n_robots=20, frame="random")
    _, b, _ = run(env_b, 150, positions=start, every=150)
    np.testing.assert_allclose(b[-1], a[-1], atol=1e-4)


def two_patches(offset: float, angle: float) -> np.ndarray:
    """Two hexagonal patches of 19 robots (spacing d_u), turned by ``angle``, centred at
    (±offset, 0)."""
    pts = np.array(
        [(i + 0.5 * j, j * math.sqrt(3) / 2) for i in range(-4, 5) for j in range(-4, 5)]
    )
    c, s = math.cos(angle), math.sin(angle)
    patch = pts[np.linalg.norm(pts, axis=1) <= 2.01] @ np.array([[c, -s], [s, c]]).T
    shift = np.array([offset, 0.0])
    return np.concatenate([patch - shift, patch + shift])


def patch_gap(pos: np.ndarray) -> float:
    return float(np.linalg.norm(pos[:19, None] - pos[None, 19:], axis=-1).min())


def test_gated_unification_unifies_two_swarms_side_by_side() -> None:
    # Facing edges 1.6 d_u apart: not linked, but within SB of each other. The robots facing
    # the gap see another swarm and unify; with s1 from the other swarm ("gated") the
    # patches join and stay one swarm. With the goal at infinity, where "gated" (one
    # triangle per robot) was measured; under the light source at a point the patches are
    # still two at steps 100 and 200 and joined at 300.
    start = two_patches(2.8, 0.0)
    env = make_env(scenario="open", n_robots=38, goal="direction")
    params = inner(env).params
    assert metrics.n_components(start, params.link_distance) == 2
    policy = LeeChongPolicy(env, reading="gated")
    _, trace, counts = run(env, 300, positions=start, policy=policy, every=100)
    assert counts[:, UNIFICATION].sum() > 0
    for pos in trace:
        assert metrics.n_components(pos, params.link_distance) == 1
    assert patch_gap(trace[-1]) < 1.1  # joined at about d_u


def test_the_ungated_triangle_unification_leaves_two_patches_apart() -> None:
    # The known weakness of A(U) read as written, with one triangle per robot (the default
    # from the claims x readings matrix until §4.3's objective, docs/controller.md §8):
    # own-swarm robots in A(U) pull the facing robots along their own patch, and the two
    # stay two swarms about 1.5 d_u apart. With the goal at infinity: a light source at a
    # point draws any two groups together (tests/test_goal_point.py).
    start = two_patches(2.8, 0.0)
    env = make_env(scenario="open", n_robots=38, goal="direction")
    params = inner(env).params
    policy = LeeChongPolicy(env, objective="triangle")
    _, trace, counts = run(env, 300, positions=start, policy=policy, every=100)
    assert counts[:, UNIFICATION].sum() > 0
    assert metrics.n_components(trace[-1], params.link_distance) == 2
    assert patch_gap(trace[-1]) > 1.4


def test_the_default_objective_joins_the_two_patches() -> None:
    # The same start under §4.3's objective (the default): the facing robots take the free
    # sites with the most robots at d_u, and the patches join as one swarm at about d_u.
    start = two_patches(2.8, 0.0)
    env = make_env(scenario="open", n_robots=38)
    params = inner(env).params
    _, trace, _ = run(env, 300, positions=start, every=100)
    assert metrics.n_components(trace[-1], params.link_distance) == 1
    assert patch_gap(trace[-1]) < 1.1


def test_gated_unification_closes_the_gap_between_parallel_swarms() -> None:
    # Edges 2.5 d_u apart, travelling side by side, one triangle per robot (the objective
    # "triangle", so that only the gated rule can join them) and the goal at infinity (a
    # light source at a point draws them together by itself). Without unification nothing
    # draws them together; with the gated rule the facing robots close the gap to about the link
    # distance (docs/controller.md: it stops there, where they stop seeing "another swarm").
    start = two_patches(3.25, 0.0)
    gaps = {}
    for min_other in (3, 99):  # 99: unification never runs
        env = make_env(scenario="open", n_robots=38, goal="direction")
        pol = LeeChongPolicy(env, reading="gated", min_other_swarm=min_other, objective="triangle")
        _, trace, _ = run(env, 200, positions=start, policy=pol, every=200)
        gaps[min_other] = patch_gap(trace[-1])
    assert gaps[99] > 2.3
    assert gaps[3] < 1.7


def test_act_on_env_batch_is_finite_and_reports_behaviours() -> None:
    env = make_env(scenario="fig9", n_robots=50)
    obs, _ = env.reset(seed=0)
    pol = LeeChongPolicy(env)
    batch = np.stack(list(obs.values()))
    actions = pol.act(batch)
    assert actions.shape == (50, 2) and actions.dtype == np.float32
    assert np.all(np.isfinite(actions)) and np.all(np.linalg.norm(actions, axis=1) <= 1 + 1e-6)
    assert pol.last_behavior.shape == (50,)
    _, codes = pol.targets(batch)
    np.testing.assert_array_equal(codes, pol.last_behavior)


# ---- slow: the paper's experiments -----------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("n_robots", [80, 100, 120])
def test_fig7_splits_merges_reaches_goal_without_entering_obstacles(n_robots: int) -> None:
    env = make_env(scenario="fig7", n_robots=n_robots)
    params = inner(env).params
    sc = params.scenario
    g = np.asarray(sc.goal)
    obs, _ = env.reset(seed=0)
    pol = LeeChongPolicy(env)
    comps, arrived_at = [], None
    for t in range(1, 1501):
        obs, *_ = env.step(pol(obs))
        pos = inner(env).positions
        assert not inner(env).world.field.contains(pos).any()
        if t % 10 == 0:
            comps.append(metrics.n_components(pos, params.link_distance))
            if arrived_at is None and np.mean(pos @ g >= sc.goal_offset) >= 0.95:
                arrived_at = t
    assert max(comps) >= 2, "the swarm never split at the obstacles"
    assert arrived_at is not None, "the swarm did not reach the goal line"
    pos = inner(env).positions
    _, labels = metrics.swarm_labels(pos, params.link_distance)
    assert np.bincount(labels).max() >= 0.9 * n_robots, "it did not merge again behind"


@pytest.mark.slow
def test_fig9_moving_obstacle_no_robot_lost() -> None:
    env = make_env(scenario="fig9", n_robots=100)
    params = inner(env).params
    sc = params.scenario
    _, trace, counts = run(env, 1000, every=100)
    pos = trace[-1]
    # No robot lost: all reach the goal line, and every robot ends with another robot next
    # to it (nearest at most 1.5 d_u; measured <= 1.22 over seeds 0-5). The moving
    # obstacle cuts the swarm, so several swarms may arrive (the paper: "two swarms traded
    # robots"), the largest holding most robots.
    assert np.mean(pos @ np.asarray(sc.goal) >= sc.goal_offset) >= 0.95
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(len(pos)) * 1e9
    assert d.min(axis=1).max() <= 1.5 * params.d_u
    _, labels = metrics.swarm_labels(pos, params.link_distance)
    assert np.bincount(labels).max() >= 60
    assert counts[:, PARTITION].sum() > 0


@pytest.mark.slow
def test_hundred_robots_in_open_form_lattice() -> None:
    env = make_env(scenario="open", n_robots=100)
    params = inner(env).params
    _, trace, _ = run(env, 500, every=500)
    counts = metrics.neighbors_at_du(trace[-1], params.d_u, params.du_tolerance)
    assert counts.mean() >= 3.2 and np.mean(counts >= 3) >= 0.75
    assert metrics.n_components(trace[-1], params.link_distance) == 1
