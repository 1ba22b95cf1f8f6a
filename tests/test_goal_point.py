"""The light-source goal: ``Scenario.goal_point``, each robot's own direction G_i, the env's
``goal`` keyword (docs/goal.md)."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

from swarm_env import flocking_v0
from swarm_env.env import FlockingEnv
from swarm_env.obstacles import Obstacle, Patrol
from swarm_env.params import FlockingParams
from swarm_env.rewards import reward_terms
from swarm_env.scenarios import SCENARIOS, Scenario, get_scenario
from swarm_env.sensing import goal_directions, observe

POINT = (3.0, 20.0)


def point_scenario(point: tuple[float, float] = POINT) -> Scenario:
    """fig7 with its light source at ``point``."""
    return get_scenario("fig7").with_goal_point(point)


def rollout(
    steps: int, seed: int = 0, **kwargs: object
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], FlockingEnv]:
    """Observations, rewards and goal_progress terms of a rollout with seeded random
    actions (the same actions whatever the goal), as (N, ...) arrays per step."""
    env = flocking_v0.parallel_env(**kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 100)
    n = env.params.n_robots
    observations, rewards, progress = [np.stack(list(obs.values()))], [], []
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 2))
        obs, rew, _, _, infos = env.step(dict(zip(env.agents, a)))
        observations.append(np.stack(list(obs.values())))
        rewards.append(np.array(list(rew.values())))
        progress.append(np.array([i["goal_progress"] for i in infos.values()]))
    return observations, rewards, progress, env


# ---- the per-robot directions ----------------------------------------------------------------
def test_goal_directions_of_known_positions() -> None:
    point = np.array([0.0, 10.0])
    axis = np.array([0.0, 1.0])
    positions = np.array([[0.0, 0.0], [-3.0, 6.0], [10.0, 10.0], [0.0, 10.0], [0.0, 10.0 + 1e-12]])
    g = goal_directions(positions, point, axis, tiny=1e-9)
    expected = np.array([[0.0, 1.0], [0.6, 0.8], [-1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(g, expected, atol=1e-15)
    assert g.shape == (5, 2) and g.dtype == np.float64
    # The input is not touched.
    assert positions[3].tolist() == [0.0, 10.0]


def test_env_senses_each_robots_own_direction_in_its_frame() -> None:
    scenario = Scenario(name="p", goal_dir=(0.0, 1.0), goal_offset=30.0, goal_point=(0.0, 10.0))
    positions = np.array([[0.0, 0.0], [-3.0, 6.0], [10.0, 10.0], [0.0, 10.0]])
    for frame in ("goal", "random"):
        env = flocking_v0.parallel_env(n_robots=4, scenario=scenario, frame=frame)
        obs, _ = env.reset(seed=5, options={"positions": positions})
        world_dirs = np.array([[0.0, 1.0], [0.6, 0.8], [-1.0, 0.0], [0.0, 1.0]])
        np.testing.assert_allclose(env.unwrapped.goal_directions, world_dirs, atol=1e-15)
        angles = env.unwrapped.world.frame_angles
        c, s = np.cos(angles), np.sin(angles)
        # The world direction rotated by -angle: the robot's frame.
        in_frame = np.column_stack(
            [
                c * world_dirs[:, 0] + s * world_dirs[:, 1],
                c * world_dirs[:, 1] - s * world_dirs[:, 0],
            ]
        )
        got = np.stack([obs[a][env.unwrapped.layout.goal] for a in env.agents])
        np.testing.assert_allclose(got, in_frame, atol=1e-7)
        if frame == "goal":  # x axis along the axis G = (0, 1): a robot at the point reads (1, 0)
            np.testing.assert_allclose(got[3], [1.0, 0.0], atol=1e-7)
            np.testing.assert_allclose(got[2], [0.0, 1.0], atol=1e-7)  # G_i = -x: left of G


def test_directions_follow_the_robots_each_step() -> None:
    _, _, _, env = rollout(30, n_robots=20, scenario=point_scenario(), max_cycles=50)
    u = env.unwrapped
    d = np.asarray(POINT) - u.positions
    np.testing.assert_allclose(u.goal_directions, d / np.linalg.norm(d, axis=1)[:, None])
    obs = u.world.observe()
    angle = u.world.frame_angles
    gx, gy = u.goal_directions.T
    np.testing.assert_allclose(obs[:, 0], np.cos(angle) * gx + np.sin(angle) * gy, atol=1e-7)


def test_env_reports_axis_point_and_directions() -> None:
    env = flocking_v0.parallel_env(n_robots=10, scenario=point_scenario())
    with pytest.raises(RuntimeError):
        _ = env.unwrapped.goal_directions
    env.reset(seed=0)
    u = env.unwrapped
    assert u.goal_dir.tolist() == [0.0, 1.0]  # the axis, not a direction to the point
    assert u.goal_point is not None and u.goal_point.tolist() == list(POINT)
    u.goal_point[0] = 99.0  # a copy
    assert u.goal_point.tolist() == list(POINT)
    state = u.state()
    n = u.params.n_robots
    assert state[2 * n : 2 * n + 2].tolist() == [0.0, 1.0]  # state() keeps the axis
    far = flocking_v0.parallel_env(n_robots=10, scenario=point_scenario().at_infinity())
    far.reset(seed=0)
    assert far.unwrapped.goal_point is None
    np.testing.assert_array_equal(far.unwrapped.goal_directions, np.tile([0.0, 1.0], (10, 1)))


# ---- the light source at infinity: today's numbers ---------------------------------------------
def test_observe_with_one_direction_equals_the_same_direction_per_robot() -> None:
    params = FlockingParams(n_robots=30, scenario="fig7")
    env = FlockingEnv(n_robots=30, scenario="fig7")
    env.reset(seed=1)
    w = env.world
    g = np.array([0.6, 0.8])
    one, _ = observe(w.positions, w.frame_angles, g, w.field, params)
    each, _ = observe(w.positions, w.frame_angles, np.tile(g, (30, 1)), w.field, params)
    np.testing.assert_array_equal(one, each)
    with pytest.raises(ValueError, match="goal_dir must have shape"):
        observe(w.positions, w.frame_angles, np.ones(3), w.field, params)
    with pytest.raises(ValueError, match="goal_dir must have shape"):
        observe(w.positions, w.frame_angles, np.ones((29, 2)), w.field, params)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_direction_run_is_the_at_infinity_scenario_bit_for_bit(name: str) -> None:
    kw = {"n_robots": 40, "max_cycles": 60, "frame": "random"}
    o1, r1, _, e1 = rollout(60, seed=2, scenario=name, goal="direction", **kw)
    o2, r2, _, e2 = rollout(60, seed=2, scenario=get_scenario(name).at_infinity(), **kw)
    assert e1.unwrapped.goal_point is None
    for a, b in zip(o1, o2, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(r1, r2, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(e1.unwrapped.positions, e2.unwrapped.positions)


def test_direction_run_senses_the_axis_and_pays_progress_along_it() -> None:
    o, _, p, env = rollout(40, seed=4, n_robots=30, scenario=point_scenario(), goal="direction")
    u = env.unwrapped
    assert u.goal_point is None and u.params.scenario.goal_point is None
    np.testing.assert_allclose(o[-1][:, :2], np.tile([1.0, 0.0], (30, 1)), atol=1e-7)
    move = u.world.last_displacement
    np.testing.assert_allclose(p[-1], move @ u.goal_dir / u.params.max_step, rtol=0, atol=1e-15)


def test_a_goal_point_changes_only_the_goal_slot_and_the_progress() -> None:
    """The dynamics do not read the goal: with the same actions the robots go the same way,
    sense the same neighbours and obstacles; only the goal slot and goal_progress differ."""
    kw = {"n_robots": 40, "max_cycles": 80, "scenario": point_scenario()}
    o1, r1, p1, e1 = rollout(80, seed=3, **kw)
    o2, r2, p2, e2 = rollout(80, seed=3, goal="direction", **kw)
    np.testing.assert_array_equal(e1.unwrapped.positions, e2.unwrapped.positions)
    for a, b in zip(o1, o2, strict=True):
        np.testing.assert_array_equal(a[:, 2:], b[:, 2:])
    assert not np.array_equal(o1[-1][:, :2], o2[-1][:, :2])
    for a, b, pa, pb in zip(r1, r2, p1, p2, strict=True):
        np.testing.assert_allclose(a - pa, b - pb, rtol=0, atol=1e-12)


# ---- the reward ------------------------------------------------------------------------------
def test_goal_progress_pays_the_move_along_the_sensed_direction() -> None:
    env = flocking_v0.parallel_env(n_robots=30, scenario=point_scenario())
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(25):
        before = u.goal_directions
        a = rng.uniform(-1, 1, (30, 2))
        _, _, _, _, infos = env.step(dict(zip(env.agents, a)))
        move = u.world.last_displacement
        got = np.array([infos[k]["goal_progress"] for k in env.agents])
        expected = np.einsum("ij,ij->i", move, before) / u.params.max_step
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        # Not the axis: robots off the axis are paid along their own direction.
        assert not np.allclose(got, move @ u.goal_dir / u.params.max_step)


def test_moving_toward_the_light_pays_full_progress_from_every_side() -> None:
    scenario = Scenario(name="p", goal_dir=(0.0, 1.0), goal_offset=30.0, goal_point=(0.0, 0.0))
    positions = np.array([[5.0, 0.0], [-5.0, 0.0], [0.0, 5.0], [0.0, -5.0], [3.0, 4.0]])
    env = flocking_v0.parallel_env(n_robots=5, scenario=scenario, frame="random")
    obs, _ = env.reset(seed=0, options={"positions": positions})
    # Each robot steps along its goal slot (its own frame): straight at the light.
    _, _, _, _, infos = env.step({a: obs[a][:2] for a in env.agents})
    for a in env.agents:
        assert infos[a]["goal_progress"] == pytest.approx(1.0, abs=1e-6)
    # The same world move (+x for all) is progress for the robot left of the light and a
    # loss for the one right of it.
    p = env.unwrapped.positions
    terms = reward_terms(
        p,
        np.tile([0.1, 0.0], (5, 1)),
        np.zeros(5, dtype=bool),
        env.unwrapped.world.neighbors,
        env.unwrapped.goal_directions,
        env.unwrapped.params,
    )
    assert terms["goal_progress"][1] == pytest.approx(1.0)
    assert terms["goal_progress"][0] == pytest.approx(-1.0)


def test_a_robot_on_the_light_source_senses_the_axis() -> None:
    scenario = Scenario(name="p", goal_dir=(1.0, 1.0), goal_offset=30.0, goal_point=(2.0, 2.0))
    positions = np.array([[2.0, 2.0], [2.0 + 1e-10, 2.0], [0.0, 0.0]])
    env = flocking_v0.parallel_env(n_robots=3, scenario=scenario)
    obs, _ = env.reset(seed=0, options={"positions": positions})
    g = env.unwrapped.goal_directions
    h = math.sqrt(0.5)
    np.testing.assert_allclose(g, [[h, h], [h, h], [h, h]], atol=1e-15)
    assert np.all(np.isfinite(np.stack(list(obs.values()))))
    np.testing.assert_allclose(obs["robot_0"][:2], [1.0, 0.0], atol=1e-7)


# ---- the scenario ----------------------------------------------------------------------------
def test_scaled_transformed_and_pickled_scenarios_keep_the_point() -> None:
    s = point_scenario()
    assert s.scaled(2.0).goal_point == (6.0, 40.0)
    assert s.scaled(2.0).scaled(0.5) == s
    assert get_scenario("fig9", 2.0).with_goal_point((6.0, 40.0)) == get_scenario(
        "fig9"
    ).with_goal_point(POINT).scaled(2.0)
    angle, offset = 0.7, (4.0, -3.0)
    t = s.transformed(angle, offset)
    c, sn = math.cos(angle), math.sin(angle)
    expected = (c * POINT[0] - sn * POINT[1] + 4.0, sn * POINT[0] + c * POINT[1] - 3.0)
    assert t.goal_point == pytest.approx(expected, abs=1e-12)
    # The axis rotates with the point; the point stays on the same side of the goal line.
    g, q = np.array(t.goal_dir), np.array(t.goal_point)
    assert float(q @ g) - t.goal_offset == pytest.approx(
        np.array(POINT) @ s.goal_dir - s.goal_offset
    )
    back = t.transformed(0.0, (-4.0, 3.0)).transformed(-angle)
    assert back.goal_point == pytest.approx(POINT, abs=1e-12)
    assert s.at_infinity().transformed(angle, offset).goal_point is None
    for obj in (s, t, s.at_infinity()):
        again = pickle.loads(pickle.dumps(obj))
        assert again.goal_point == obj.goal_point
        # (A rotated axis may come back a rounding step off: unpickling normalises goal_dir
        # again, as it did before goal points. So t is compared on its point only.)
        if obj is not t:
            assert again == obj and hash(again) == hash(obj)
            assert copy.deepcopy(obj) == obj
    assert s != s.at_infinity() and s != s.with_goal_point((3.0, 21.0))
    assert s.at_infinity() == get_scenario("fig7").at_infinity()


def test_extent_holds_the_goal_point() -> None:
    s = get_scenario("open")
    assert s.with_goal_point((0.0, 500.0)).extent(100) == 500.0
    assert s.with_goal_point((-700.0, 1.0)).extent(100) == 700.0
    with pytest.raises(ValueError, match="reaches"):
        flocking_v0.parallel_env(scenario=s.with_goal_point((0.0, 2e9)))


@pytest.mark.parametrize(
    "bad", [(1.0,), (1.0, 2.0, 3.0), "ab", 3.0, (math.nan, 0.0), (0.0, math.inf), (True, 1.0)]
)
def test_bad_goal_points_are_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="goal_point"):
        Scenario(name="x", goal_point=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="goal_point"):
        get_scenario("fig7").with_goal_point(bad)  # type: ignore[arg-type]


def test_numpy_goal_points_are_plain_floats() -> None:
    s = Scenario(name="x", goal_point=np.array([1, 2]))  # type: ignore[arg-type]
    assert s.goal_point == (1.0, 2.0) and type(s.goal_point[0]) is float


@pytest.mark.parametrize("bad", ["pint", "Point", "", 3, None])
def test_bad_goal_keyword_is_refused_with_a_hint(bad: object) -> None:
    with pytest.raises(ValueError, match="goal must be one of") as info:
        flocking_v0.parallel_env(n_robots=5, goal=bad)
    if bad == "pint":
        assert "did you mean 'point'" in str(info.value)


def test_env_with_a_goal_point_survives_pickle_and_deepcopy() -> None:
    env = flocking_v0.parallel_env(n_robots=20, scenario=point_scenario())
    env.reset(seed=0)
    env.step({a: np.array([0.5, 0.2]) for a in env.agents})
    for other in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert other.unwrapped.goal_point.tolist() == list(POINT)
        a = {k: np.array([0.3, -0.4]) for k in env.agents}
        o1, r1, *_ = copy.deepcopy(env).step(a)
        o2, r2, *_ = other.step(a)
        for k in a:
            np.testing.assert_array_equal(o1[k], o2[k])
            assert r1[k] == r2[k]


# ---- symmetry --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "angle, offset", [(0.0, (7.0, -2.0)), (1.1, (0.0, 0.0)), (-2.5, (3.0, 5.0))]
)
def test_observations_and_rewards_are_rotation_and_translation_equivariant(
    angle: float, offset: tuple[float, float]
) -> None:
    """A rotated and translated world, its light source moved like a position, gives every
    robot the same observation (its frame turns with the world) and the same reward."""
    base = point_scenario()
    moved = base.transformed(angle, offset)
    rng = np.random.default_rng(0)
    n = 25
    # Start positions in the start box, rotated with the world.
    env0 = flocking_v0.parallel_env(n_robots=n, scenario=base)
    env0.reset(seed=0)
    p0 = env0.unwrapped.positions
    c, s = math.cos(angle), math.sin(angle)
    p1 = p0 @ np.array([[c, -s], [s, c]]).T + np.asarray(offset)
    env1 = flocking_v0.parallel_env(n_robots=n, scenario=moved)
    o0, _ = env0.reset(seed=0, options={"positions": p0})
    o1, _ = env1.reset(seed=0, options={"positions": p1})
    for k in o0:
        np.testing.assert_allclose(o0[k], o1[k], atol=2e-5)
    for _ in range(20):
        a = {k: rng.uniform(-1, 1, 2) for k in env0.agents}
        o0, r0, *_ = env0.step(a)
        o1, r1, *_ = env1.step(a)
        for k in o0:
            np.testing.assert_allclose(o0[k], o1[k], atol=2e-5)
            assert r0[k] == pytest.approx(r1[k], abs=1e-6)


# ---- rendering -------------------------------------------------------------------------------
def _light_pixels(frame: np.ndarray | None) -> np.ndarray:
    from swarm_env.render import LIGHT_COLOR

    assert frame is not None

    return np.argwhere(np.all(frame == np.array(LIGHT_COLOR, dtype=np.uint8), axis=-1))


def test_render_draws_the_light_source_or_an_arrow_at_the_edge() -> None:
    inside = flocking_v0.parallel_env(
        n_robots=20, scenario=point_scenario(), render_mode="rgb_array"
    )
    inside.reset(seed=0)
    pix = _light_pixels(inside.render())
    assert len(pix) > 20
    # Where the star is: at the point's pixel.
    spec = inside.unwrapped.render_spec()
    from swarm_env.render import _make_transform

    h, w = 640, 640
    tf = _make_transform(spec.bounds, w, h, max(2, round(0.05 * min(w, h))))
    px, py = tf(np.array(POINT))
    assert np.hypot(pix[:, 1].mean() - px, pix[:, 0].mean() - py) < 3
    far = flocking_v0.parallel_env(
        n_robots=20, scenario=point_scenario((0.0, 400.0)), render_mode="rgb_array"
    )
    far.reset(seed=0)
    pix = _light_pixels(far.render())
    assert len(pix) > 20
    assert pix[:, 0].max() < 0.15 * h  # an arrow at the top edge, toward the source
    assert abs(pix[:, 1].mean() - 0.5 * w) < 0.1 * w
    none = flocking_v0.parallel_env(
        n_robots=20, scenario=point_scenario().at_infinity(), render_mode="rgb_array"
    )
    none.reset(seed=0)
    assert len(_light_pixels(none.render())) == 0


def test_render_spec_refuses_a_bad_goal_point() -> None:
    from swarm_env.render import RenderSpec, render_frame

    spec = RenderSpec(
        positions=np.zeros((1, 2)),
        polygons=[],
        goal_dir=np.array([0.0, 1.0]),
        bounds=(-1, 1, -1, 1),
        goal_point=np.array([np.nan, 0.0]),
    )
    with pytest.raises(ValueError, match="goal_point"):
        render_frame(spec)


# ---- the adapters over the world -------------------------------------------------------------
def test_vec_env_steps_a_goal_point_world() -> None:
    pytest.importorskip("stable_baselines3")
    from training.sb3.vec_env import FlockingVecEnv

    vec = FlockingVecEnv(n_worlds=2, seed=0, n_robots=10, scenario=point_scenario())
    obs = vec.reset()
    env = flocking_v0.parallel_env(n_robots=10, scenario=point_scenario())
    ref, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[:10], np.stack(list(ref.values())))
    a = np.random.default_rng(0).uniform(-1, 1, (20, 2)).astype(np.float32)
    vec.step_async(a)
    obs, rew, _, _ = vec.step_wait()
    ref, rref, *_ = env.step(dict(zip(env.agents, a[:10])))
    np.testing.assert_array_equal(obs[:10], np.stack(list(ref.values())))
    np.testing.assert_allclose(rew[:10], list(rref.values()), rtol=1e-6)


def test_moving_obstacle_world_with_a_goal_point_runs() -> None:
    mover = Obstacle(
        np.array([[-1.0, 4.0], [1.0, 4.0], [1.0, 6.0], [-1.0, 6.0]]),
        motion=Patrol(start=(-5.0, 0.0), end=(5.0, 0.0), speed=0.2),
    )
    scenario = Scenario(name="m", obstacles=(mover,), goal_offset=15.0, goal_point=(0.0, 25.0))
    o, r, p, _ = rollout(60, n_robots=30, scenario=scenario, max_cycles=60)
    assert all(np.isfinite(x).all() for x in o + r + p)


# ---- the named scenarios: the paper's light source -------------------------------------------
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_named_scenarios_have_the_light_source_beyond_the_goal_line(name: str) -> None:
    from swarm_env.scenarios import LIGHT_SOURCE_BEYOND_GOAL_LINE

    for d_u in (1.0, 0.37, 3.3):
        s = get_scenario(name, d_u)
        assert s.goal_point is not None
        g = np.array(s.goal_dir)
        q = np.array(s.goal_point)
        # On the axis, LIGHT_SOURCE_BEYOND_GOAL_LINE d_u beyond the goal line.
        assert q @ g - s.goal_offset == pytest.approx(LIGHT_SOURCE_BEYOND_GOAL_LINE * d_u)
        assert abs(q @ np.array([-g[1], g[0]])) < 1e-12 * d_u
        assert s == get_scenario(name).scaled(d_u)
    env = flocking_v0.parallel_env(n_robots=10, scenario=name)
    assert env.unwrapped.goal_point is not None
    assert env.unwrapped.goal_point.tolist() == list(get_scenario(name).goal_point or ())
    far = flocking_v0.parallel_env(n_robots=10, scenario=name, goal="direction")
    assert far.unwrapped.goal_point is None
    assert far.unwrapped.params.scenario == get_scenario(name).at_infinity()
    assert far.unwrapped.goal == "direction" and env.unwrapped.goal == "point"


def test_direction_keyword_keeps_the_scenarios_units() -> None:
    far = flocking_v0.parallel_env(n_robots=10, scenario="fig9", d_u=2.0, goal="direction")
    assert far.unwrapped.params.scenario == get_scenario("fig9", 2.0).at_infinity()
    assert far.unwrapped.params.sensing_radius == 7.0
