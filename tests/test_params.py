"""FlockingParams: scaling with d_u, NumPy scalars, bounds that keep the maths finite, the
memory estimate, unknown keys, and the generated parameter docs."""

from __future__ import annotations

import pickle
import runpy
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_env import FlockingParams, RewardWeights, Scenario, flocking_v0, get_scenario
from swarm_env.obstacles import Obstacle, Patrol
from swarm_env.params import MEMORY_LIMIT_ENV, params_table
from swarm_env.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parent.parent


# ---- named scenarios scale with d_u (fault 3) --------------------------------------------
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_named_scenario_is_built_in_units_of_d_u(name: str) -> None:
    one = FlockingParams(scenario=name, d_u=1.0).scenario
    two = FlockingParams(scenario=name, d_u=2.0).scenario
    assert two == get_scenario(name, 2.0) == one.scaled(2.0)
    assert two.goal_offset == 2 * one.goal_offset
    assert two.start_box(100) == tuple(2 * v for v in one.start_box(100))
    assert two.min_start_spacing == 2 * one.min_start_spacing
    assert two.bounds == tuple(2 * v for v in one.bounds or ())
    for a, b in zip(one.obstacles, two.obstacles, strict=True):
        np.testing.assert_array_equal(b.vertices, 2 * a.vertices)
        if a.motion is not None:
            assert b.motion == Patrol(
                tuple(2 * v for v in a.motion.start),  # type: ignore[arg-type]
                tuple(2 * v for v in a.motion.end),  # type: ignore[arg-type]
                2 * a.motion.speed,
            )


def _rollout(d_u: float, scenario: str, steps: int = 40) -> dict[str, Any]:
    """Positions, observations and rewards of a seeded random rollout with actions in units
    of max_step (the same actions at every d_u)."""
    env = flocking_v0.parallel_env(n_robots=30, scenario=scenario, d_u=d_u, max_cycles=steps)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(5)
    out: dict[str, list[np.ndarray]] = {"positions": [env.unwrapped.positions], "obs": [], "r": []}
    out["obs"].append(np.stack([obs[a] for a in env.possible_agents]))
    while env.agents:
        actions = dict(zip(env.agents, rng.uniform(-1.2, 1.2, (30, 2)), strict=True))
        obs, rewards, *_ = env.step(actions)
        out["positions"].append(env.unwrapped.positions)
        out["r"].append(np.array([rewards[a] for a in env.possible_agents]))
        if obs:
            out["obs"].append(np.stack([obs[a] for a in env.possible_agents]))
    out["start_box"] = [np.array(env.unwrapped.world.scenario.start_box(30))]
    out["obstacles"] = env.unwrapped.obstacles
    return {k: np.array(v) if k != "obstacles" else v for k, v in out.items()}


@pytest.mark.parametrize("scenario", ["fig7", "fig9", "corridor"])
def test_a_d_u_2_world_is_the_d_u_1_world_scaled_by_2(scenario: str) -> None:
    one, two = _rollout(1.0, scenario), _rollout(2.0, scenario)
    # Doubling is exact in binary floating point: the same seed gives the same draws, so
    # start positions, every move and every obstacle cut scale exactly.
    np.testing.assert_array_equal(two["start_box"], 2 * one["start_box"])
    for a, b in zip(one["obstacles"], two["obstacles"], strict=True):
        np.testing.assert_array_equal(b, 2 * a)
    np.testing.assert_array_equal(two["positions"], 2 * one["positions"])
    layout = FlockingParams().layout
    lengths = np.r_[layout.neighbors, layout.lidar]  # the parts of obs that are lengths
    np.testing.assert_array_equal(two["obs"][..., lengths], 2 * one["obs"][..., lengths])
    # Rewards are in units of d_u and max_step: the same numbers.
    np.testing.assert_allclose(two["r"], one["r"], rtol=1e-12, atol=1e-12)


def test_an_explicit_scenario_is_used_as_given_whatever_d_u() -> None:
    custom = get_scenario("fig7")
    assert FlockingParams(scenario=custom, d_u=2.0).scenario is custom
    assert FlockingParams(scenario=custom.scaled(2.0), d_u=2.0).scenario == get_scenario("fig7", 2)


def test_replace_derives_again_what_was_left_to_the_defaults() -> None:
    p = FlockingParams(scenario="fig9", safety_distance=0.4)
    q = p.replace(d_u=2.0)
    assert q.sensing_radius == 7.0 and q.max_step == 0.2 and q.d_v == 2.4
    assert q.safety_distance == 0.4  # given explicitly: kept
    assert q.scenario == get_scenario("fig9", 2.0)
    assert q.replace(d_u=1.0) == p
    assert pickle.loads(pickle.dumps(q)).replace(d_u=1.0) == p
    weights = {"safety": 2.0}
    r = FlockingParams(reward_weights=weights)
    weights["safety"] = 5.0  # the caller's dict is not the params' state
    assert r.replace(n_robots=3).reward_weights.safety == 2.0


# ---- NumPy scalars (fault 4) ---------------------------------------------------------------
NUMPY_VALUES: list[tuple[str, Any, Any]] = [
    ("n_robots", np.int64(10), 10),
    ("n_robots", np.int32(10), 10),
    ("n_robots", np.uint16(10), 10),
    ("d_u", np.float32(2.0), 2.0),
    ("d_u", np.int64(2), 2.0),
    ("sensing_radius", np.float32(3.0), 3.0),
    ("d_v", np.float16(1.25), 1.25),
    ("max_step", np.float64(0.125), 0.125),
    ("dt", np.float32(0.5), 0.5),
    ("max_cycles", np.int64(30), 30),
    ("activation_prob", np.float32(0.25), 0.25),
    ("n_neighbors", np.int8(8), 8),
    ("n_lidar_rays", np.int64(16), 16),
    ("safety_distance", np.float32(0.5), 0.5),
    ("du_tolerance", np.float32(0.125), 0.125),
]


@pytest.mark.parametrize(("name", "value", "stored"), NUMPY_VALUES)
def test_numpy_scalars_are_accepted_and_stored_as_python_numbers(
    name: str, value: Any, stored: Any
) -> None:
    p = FlockingParams(**{name: value})
    assert getattr(p, name) == stored and type(getattr(p, name)) is type(stored)
    env = flocking_v0.parallel_env(**{name: value, "n_robots": 10, "max_cycles": 3})
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})


def test_numpy_reward_weights_are_accepted() -> None:
    weights = {"safety": np.float32(2.5), "isolation": np.int64(0)}
    p = FlockingParams(reward_weights=weights)
    assert p.reward_weights == RewardWeights(safety=2.5, isolation=0.0)
    assert type(p.reward_weights.safety) is float
    assert RewardWeights(goal_progress=np.float64(3)).goal_progress == 3.0


def test_resolved_attributes_have_their_precise_types() -> None:
    p = FlockingParams(reward_weights={"safety": 2})
    assert isinstance(p.scenario, Scenario) and isinstance(p.reward_weights, RewardWeights)
    for name in ("sensing_radius", "d_v", "max_step", "safety_distance"):
        assert type(getattr(p, name)) is float


# ---- bounds that keep the maths finite (fault 7) -------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"sensing_radius": 1e39}, "sensing_radius"),
        ({"d_u": 1e-170}, "d_u"),
        ({"d_u": 1e200}, "d_u"),
        ({"max_step": 1e300}, "max_step"),
        ({"d_u": np.nextafter(1e-6, 0)}, "d_u"),
        ({"d_u": np.nextafter(1e6, 2e6)}, "d_u"),
        ({"sensing_radius": np.nextafter(1e3, 2e3)}, "sensing_radius"),
        ({"d_u": 2.0, "sensing_radius": np.nextafter(2e3, 3e3)}, "sensing_radius"),
        ({"d_v": np.nextafter(1e-3, 0)}, "d_v"),
        ({"max_step": np.nextafter(1e3, 2e3)}, "max_step"),
        ({"safety_distance": np.nextafter(1e-3, 0)}, "safety_distance"),
        ({"dt": 1e7}, "dt"),
        ({"max_cycles": 10**10 + 1}, "max_cycles"),
        ({"max_step": 1e3, "max_cycles": 10**6 + 1}, "max_cycles"),
        ({"reward_weights": {"safety": np.nextafter(1e6, 2e6)}}, "reward_weights.safety"),
        ({"reward_weights": {"goal_progress": 1e300}}, "reward_weights.goal_progress"),
    ],
)
def test_values_that_would_break_the_maths_are_refused(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        FlockingParams(**kwargs)


def _finite_rollout(**kwargs: Any) -> None:
    """A short rollout at the given parameters: spaces, observations, rewards, terms and
    metrics are finite (NaN allowed only where a metric is undefined), with no warning."""
    env = flocking_v0.parallel_env(**{"n_robots": 12, "max_cycles": 4, **kwargs})
    space = env.observation_space(env.possible_agents[0])
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obs, _ = env.reset(seed=1)
        rng = np.random.default_rng(2)
        while env.agents:
            batch = np.stack([obs[a] for a in env.agents])
            assert np.all(np.isfinite(batch)) and space.contains(batch[0])
            actions = dict(zip(env.agents, rng.uniform(-1, 1, (12, 2)), strict=True))
            obs, rewards, _, _, infos = env.step(actions)
            assert np.all(np.isfinite(list(rewards.values())))
            assert all(np.isfinite(v) for info in infos.values() for v in info.values())
            metrics = env.unwrapped.metrics()
            for key, value in metrics.items():
                if isinstance(value, float) and key != "min_obstacle_clearance":
                    assert not np.isinf(value), key


@pytest.mark.parametrize(
    "kwargs",
    [
        {"d_u": 1e-6},
        {"d_u": 1e6},
        {"d_u": 1e6, "sensing_radius": 1e9, "max_step": 1e9, "d_v": 1e9},
        {"d_u": 1e-6, "sensing_radius": 1e-9, "max_step": 1e-9, "safety_distance": 1e-9},
        {"sensing_radius": 1e3, "n_neighbors": 64},
        {"sensing_radius": 1e-3},
        {"max_step": 1e3, "max_cycles": 4},
        {"reward_weights": dict.fromkeys(RewardWeights().__dict__, 1e6)},
        {"dt": 1e6},
    ],
)
@pytest.mark.parametrize("scenario", ["fig7", "fig9"])
def test_values_at_the_bounds_give_finite_worlds(kwargs: dict, scenario: str) -> None:
    _finite_rollout(scenario=scenario, **kwargs)


def test_a_scenario_beyond_the_coordinate_limit_is_refused() -> None:
    far = Scenario("far", start_center=(0.0, 2e9))
    with pytest.raises(ValueError, match="1e9·d_u"):
        FlockingParams(scenario=far)
    FlockingParams(scenario=far, d_u=10.0)  # 2e9 < 1e10: fine
    wall = Obstacle.rectangle(0.0, 1.0, 5.0, 6.0)
    moving = Obstacle(wall.vertices, Patrol((0.0, 0.0), (0.0, 1.5e9), 1.0))
    with pytest.raises(ValueError, match="'patrol' reaches"):
        FlockingParams(scenario=Scenario("patrol", obstacles=(moving,)))
    fast = Obstacle(wall.vertices, Patrol((0.0, 0.0), (0.0, 1.0), 1e300))
    with pytest.raises(ValueError, match=r"obstacles\[0\]\.motion\.speed must be <= 1e9·d_u"):
        FlockingParams(scenario=Scenario("fast", obstacles=(fast,)))
    with pytest.raises(ValueError, match="start box"):
        FlockingParams(scenario=Scenario("big", start_area_per_robot=1e17), n_robots=100)


# ---- memory estimate (fault 8) -------------------------------------------------------------
def test_estimated_bytes_follows_its_documented_formula() -> None:
    p = FlockingParams(n_robots=1000, n_neighbors=16, n_lidar_rays=32, scenario="fig7")
    edges = sum(len(ob.vertices) for ob in p.scenario.obstacles)
    assert p.estimated_bytes == 1000 * (800 + 120 * 16 + 16 * 32) + edges * (400 + 8 * 32)
    q = p.replace(frame="random")
    assert q.estimated_bytes == p.estimated_bytes + 1000 * 16 * 32
    assert FlockingParams(n_robots=100_000).estimated_bytes < 400e6


@pytest.mark.parametrize(
    "kwargs",
    [{"n_robots": 10**9}, {"n_robots": 10**7, "n_neighbors": 4096}],
)
def test_absurd_sizes_fail_fast_saying_how_much_memory_they_need(
    kwargs: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(MEMORY_LIMIT_ENV, str(64e9))
    with pytest.raises(ValueError, match=r"would need about [0-9.e+]+ GB .* limit of 64 GB"):
        flocking_v0.parallel_env(**kwargs)


@pytest.mark.parametrize(("name", "cap"), [("n_neighbors", 4096), ("n_lidar_rays", 4096)])
def test_observation_sizes_are_capped(name: str, cap: int) -> None:
    FlockingParams(**{name: cap, "n_robots": 10})
    for value in (cap + 1, 10**9):
        with pytest.raises(ValueError, match=f"{name} must be an int >= .* and <= {cap}"):
            FlockingParams(**{name: value, "n_robots": 10})


def test_the_memory_limit_is_physical_memory_or_the_environment_variable(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(MEMORY_LIMIT_ENV, raising=False)
    with pytest.raises(ValueError, match="physical memory"):
        FlockingParams(n_robots=10**9, n_neighbors=4096)  # ~500 TB: more than any machine has
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "1e6")
    with pytest.raises(ValueError, match=MEMORY_LIMIT_ENV):
        FlockingParams(n_robots=1000)
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "lots")
    with pytest.raises(ValueError, match=f"{MEMORY_LIMIT_ENV} must be a number of bytes"):
        FlockingParams()


# ---- unknown keys --------------------------------------------------------------------------
def test_unknown_keywords_raise_type_error_with_the_closest_name() -> None:
    with pytest.raises(TypeError, match=r"'sensing_radiu'.*did you mean 'sensing_radius'"):
        FlockingParams.from_kwargs(sensing_radiu=3.0)
    with pytest.raises(TypeError, match="did you mean 'n_robots'"):
        FlockingParams().replace(n_robot=3)
    with pytest.raises(TypeError, match="did you mean 'max_cycles'"):
        flocking_v0.parallel_env(max_cycle=3)


def test_unknown_names_in_values_get_a_suggestion_too() -> None:
    with pytest.raises(ValueError, match=r"'safty'.*did you mean 'safety'"):
        FlockingParams(reward_weights={"safty": 1.0})
    with pytest.raises(ValueError, match="did you mean 'corridor'"):
        FlockingParams(scenario="coridor")
    with pytest.raises(ValueError, match="did you mean 'asynchronous'"):
        FlockingParams(activation="asynchronus")


# ---- generated parameter docs ------------------------------------------------------------
def test_params_table_lists_every_field_with_its_default() -> None:
    table = params_table()
    for name in FlockingParams.names():
        assert f"| `{name}` |" in table
    assert "| `sensing_radius` | 3.5·d_u |" in table and "| `n_robots` | `100` |" in table
    assert "[1e-6, 1e6]" in table  # the bounds of d_u, from its docstring
    weights = params_table(RewardWeights)
    assert weights.count("\n| `") == len(RewardWeights.__dataclass_fields__)


def test_committed_parameter_docs_are_current(capsys: pytest.CaptureFixture[str]) -> None:
    main = runpy.run_path(str(ROOT / "scripts" / "gen_param_docs.py"))["main"]
    assert main(["--check"]) == 0, capsys.readouterr().err


def test_the_env_docstring_lists_every_parameter_from_the_generated_table() -> None:
    from swarm_env.env import FlockingEnv

    doc = FlockingEnv.__doc__ or ""
    assert "{arguments}" not in doc
    arguments = doc[doc.index("## Arguments") : doc.index("## Version History")]
    for name in FlockingParams.names():
        assert f"| `{name}` |" in arguments, name


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_robots": 10**12}, r"n_robots must be an int >= 1 and <= 1e\+09"),
        ({"n_robots": 10**400}, r"n_robots must be an int >= 1 and <= 1e\+09"),
        ({"max_cycles": 10**400}, r"max_cycles must be <= 10000000000 for max_step"),
        ({"d_u": 10**400}, r"d_u must be a finite number >= 1e-06"),
        ({"reward_weights": {"safety": 10**400}}, r"reward_weights.safety must be a finite"),
    ],
)
def test_integers_beyond_the_float_range_are_refused_in_one_line(
    kwargs: dict, message: str
) -> None:
    """Python ints have no size limit: one too big for a float must be a clear ValueError,
    not an OverflowError from the arithmetic of a later check."""
    with pytest.raises(ValueError, match=message):
        FlockingParams(**kwargs)


def test_a_numpy_string_choice_is_stored_as_a_plain_str() -> None:
    p = FlockingParams(activation=np.str_("asynchronous"), frame=np.str_("random"))
    assert type(p.activation) is str and type(p.frame) is str
