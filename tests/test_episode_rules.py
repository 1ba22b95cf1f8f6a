"""The episode rules the world owns, checked through both adapters.

Seeding, start positions, action validation, truncation and "reset first" live once, in
``swarm_env.world`` and ``swarm_env.inputs``; ``FlockingEnv`` (PettingZoo) and
``FlockingVecEnv`` (SB3) only reshape. So the same input must be accepted or refused the
same way through either adapter (a contract test over both, in the spirit of SB3's
tests/test_vec_envs.py), and a refused call must change nothing.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from swarm_env import flocking_v0
from swarm_env.env import FlockingEnv
from swarm_env.params import COORDINATE_LIMIT_DU as POSITION_LIMIT
from swarm_env.world import StepResult
from training.sb3.vec_env import FlockingVecEnv

N = 3
KWARGS: dict[str, Any] = {"n_robots": N, "scenario": "fig9", "max_cycles": 50}  # fig9 moves
KW2: dict[str, Any] = {"n_robots": 2, "scenario": "open"}


def snapshot(env: FlockingEnv) -> dict[str, Any]:
    """Everything a reset writes, to check that a refused one wrote nothing."""
    w = env.world
    assert w.rng is not None
    return {
        "t": w.t,
        "positions": w.positions.copy(),
        "start": w.start_positions.copy(),
        "frames": w.frame_angles.copy(),
        "obstacles": [p.copy() for p in w.field.polygons],
        "rng": copy.deepcopy(w.rng.bit_generator.state),
        "contacts": w.contact_count,
        "running": getattr(w, "running", None),  # (the old world had no such flag)
    }


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key == "obstacles":
            for p, q in zip(a[key], b[key], strict=True):
                np.testing.assert_array_equal(p, q)
        elif isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


def stepped_env(steps: int = 6) -> FlockingEnv:
    env = flocking_v0.parallel_env(**KWARGS)
    env.reset(seed=1)
    for _ in range(steps):
        env.step({a: np.array([0.5, 0.2]) for a in env.agents})
    return env


BAD_RESETS = [
    ({"seed": 5, "options": {"positions": np.full((N, 2), np.nan)}}, "finite"),
    ({"seed": 5, "options": {"positions": np.zeros((N + 1, 2))}}, "shape"),
    ({"seed": 5, "options": {"positions": np.array([[0, 0], [1, 0], [2, 0]]) + 0j}}, "real"),
    ({"seed": -1}, "seed must be an int >= 0"),
    ({"seed": True}, "seed must be an int"),
    ({"seed": 1.5}, "seed must be an int"),
    ({"seed": "7"}, "seed must be an int"),
]


@pytest.mark.parametrize(("kwargs", "match"), BAD_RESETS)
def test_a_refused_reset_changes_nothing(kwargs: dict[str, Any], match: str) -> None:
    """Fault 2: the step count, the moving obstacle, the generator and the robots stay."""
    env = stepped_env()
    twin = stepped_env()
    before = snapshot(env)
    with pytest.raises(ValueError, match=match):
        env.reset(**kwargs)
    assert_same(snapshot(env), before)
    # And the episode runs on exactly as if the call had never been made.
    for _ in range(3):
        a = {ag: np.array([0.3, -0.4]) for ag in env.agents}
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        assert r1 == r2
        np.testing.assert_array_equal(np.stack(list(o1.values())), np.stack(list(o2.values())))


def test_a_refused_first_reset_leaves_the_env_unreset() -> None:
    env = flocking_v0.parallel_env(**KWARGS)
    with pytest.raises(ValueError, match="finite"):
        env.reset(seed=0, options={"positions": np.full((N, 2), np.nan)})
    assert env.world.rng is None  # no generator was made either
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({a: np.zeros(2) for a in env.agents})


def test_a_failed_start_draw_gives_the_generator_back(monkeypatch: pytest.MonkeyPatch) -> None:
    """No room for the robots: the draws already made on the world's generator are undone,
    in one world and across the worlds of a VecEnv."""
    from swarm_env import world as world_module

    def no_room(scenario: Any, n: int, rng: np.random.Generator, **kw: Any) -> np.ndarray:
        rng.uniform(size=n)  # some draws, then no room
        raise ValueError("could not place the robots")

    env = flocking_v0.parallel_env(**KWARGS)
    env.reset(seed=3)
    before = snapshot(env)
    venv = FlockingVecEnv(n_worlds=2, seed=0, **KWARGS)
    venv.reset()
    vec_before = [snapshot(e) for e in venv.envs]
    monkeypatch.setattr(world_module, "sample_start_positions", no_room)
    with pytest.raises(ValueError, match="could not place"):
        env.reset()
    assert_same(snapshot(env), before)
    with pytest.raises(ValueError, match="reset of world 0: could not place"):
        venv.reset()
    for e, snap in zip(venv.envs, vec_before, strict=True):
        assert_same(snapshot(e), snap)


def test_vec_env_reset_resets_no_world_before_refusing() -> None:
    """Fault 2, VecEnv: every world's start is checked before any world is reset."""
    venv = FlockingVecEnv(n_worlds=3, seed=0, **KWARGS)
    venv.reset()
    for _ in range(4):
        venv.step(np.full((venv.num_envs, 2), 0.5))
    before = [snapshot(e) for e in venv.envs]
    good = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    bad = np.full((N, 2), np.nan)
    # set_options checks at once and keeps the pending options as they were
    with pytest.raises(ValueError, match="options of world 1: positions must be finite"):
        venv.set_options([{"positions": good}, {"positions": bad}, {}])
    assert venv._options == [{}] * venv.num_envs
    # and reset checks every world first, even options set behind set_options' back
    venv.seed(7)
    seeds = list(venv._seeds)
    options = [{"positions": good}] * N + [{"positions": bad}] * N + [{}] * N
    venv._options = options
    with pytest.raises(ValueError, match="reset of world 1: positions must be finite"):
        venv.reset()
    for env, snap in zip(venv.envs, before, strict=True):
        assert_same(snapshot(env), snap)
    assert venv._seeds == seeds and venv._options is options  # still pending
    assert venv.get_attr("t") == [4] * venv.num_envs


def test_vec_env_keeps_its_seeds_and_options_in_sb3s_fields() -> None:
    venv = FlockingVecEnv(n_worlds=2, n_robots=2, scenario="open")
    assert venv.seed(np.int64(3)) == [3, 3, 4, 4]
    assert venv._seeds == [3, 3, 4, 4]
    start = np.array([[0.0, 0.0], [1.0, 0.0]])
    venv.set_options({"positions": start})
    assert len(venv._options) == venv.num_envs
    np.testing.assert_array_equal(venv._options[3]["positions"], start)
    venv.reset()
    assert venv._seeds == [None] * 4 and venv._options == [{}] * 4  # used once
    # np.int64 seeds are seeds (fault 4), equal to the same Python int
    a = FlockingVecEnv(n_worlds=2, seed=np.int64(3), n_robots=2, scenario="open").reset()
    np.testing.assert_array_equal(a, FlockingVecEnv(n_worlds=2, seed=3, **KW2).reset())


def test_numpy_integer_seed_is_the_same_seed() -> None:
    env = flocking_v0.parallel_env(**KW2)
    a, _ = env.reset(seed=np.int64(5))
    b, _ = env.reset(seed=5)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


# ---- one action rule for both adapters ------------------------------------------------

# (robot 1's action, accepted?) : the other robots act with zeros.
ACTIONS: list[tuple[str, Any, bool]] = [
    ("float64", np.array([0.3, -0.2]), True),
    ("float32", np.array([0.3, -0.2], dtype=np.float32), True),
    ("int", np.array([1, 0]), True),
    ("uint8", np.array([1, 0], dtype=np.uint8), True),
    ("list of floats", [0.3, -0.2], True),
    ("tuple of ints", (1, 0), True),
    ("numpy scalars", [np.float32(0.3), np.int64(0)], True),
    ("object array of floats", np.array([0.3, -0.2], dtype=object), True),
    ("huge int, clipped", [10**20, 0], True),
    ("huge float, clipped", np.array([1e300, -1e300]), True),
    ("bool array", np.array([True, False]), False),
    ("bool in a list", [True, 0.5], False),
    ("numpy bool in a list", [np.bool_(True), 0.5], False),
    ("complex array", np.array([1 + 0j, 0]), False),
    ("complex in a list", [1 + 0j, 0.0], False),
    ("str array", np.array(["a", "b"]), False),
    ("str", "ab", False),
    ("object array with a str", np.array([0.1, "a"], dtype=object), False),
    ("None", None, False),
    ("NaN", np.array([np.nan, 0.0]), False),
    ("inf", [np.inf, 0.0], False),
    ("int beyond float64", [10**400, 0], False),
    ("ragged", [0.1, [0.2, 0.3]], False),
    ("shape (3,)", np.zeros(3), False),
    ("shape (2, 1)", np.zeros((2, 1)), False),
    ("scalar", 0.5, False),
]


def step_parallel(value: Any) -> tuple[FlockingEnv, Callable[[], Any]]:
    env = flocking_v0.parallel_env(n_robots=N, scenario="open")
    env.reset(seed=0)
    actions = {a: np.zeros(2) for a in env.agents}
    actions["robot_1"] = value
    return env, lambda: env.step(actions)


def step_vec(value: Any, as_array: bool) -> tuple[FlockingEnv, Callable[[], Any]]:
    venv = FlockingVecEnv(n_worlds=1, seed=0, n_robots=N, scenario="open")
    venv.reset()
    batch: Any = [np.zeros(2), value, np.zeros(2)]  # one action per sub-env
    if as_array:
        # One array for the batch, as SB3 passes it: the value's dtype is the batch's.
        batch = np.array(batch, dtype=value.dtype)
    return venv.envs[0], lambda: venv.step(batch)


def _array_form_exists(value: Any) -> bool:
    """Whether the value is an array that stacks into a (3, 2) batch of its own dtype."""
    return isinstance(value, np.ndarray) and value.shape == (2,) and value.dtype.kind != "O"


@pytest.mark.parametrize(("case", "value", "ok"), ACTIONS, ids=[c[0] for c in ACTIONS])
def test_both_adapters_accept_and_refuse_the_same_actions(case: str, value: Any, ok: bool):
    """Faults 5 and 6: one rule, whichever adapter, whatever the mix of types."""
    runs = [("parallel", *step_parallel(value), "robot_1")]
    runs.append(("vec list", *step_vec(value, as_array=False), r"sub-env 1 \(world 0, robot 1\)"))
    if _array_form_exists(value):
        runs.append(("vec array", *step_vec(value, as_array=True), r"sub-env 1|dtype"))
    moved = []
    for name, env, step, who in runs:
        p0 = env.positions
        if ok:
            step()
            assert env.t == 1, name
            moved.append(env.positions - p0)
        else:
            with pytest.raises(ValueError, match=who) as info:
                step()
            assert "\n" not in str(info.value), name
            assert env.t == 0, name
            np.testing.assert_array_equal(env.positions, p0)
    # Accepted actions move the robots alike through both adapters.
    for d in moved[1:]:
        np.testing.assert_array_equal(d, moved[0])


def test_huge_actions_are_clipped_like_unit_ones() -> None:
    """Fault 5: 10**20 is a real number; out-of-range values are clipped, as documented."""
    e1, step1 = step_parallel([10**20, 0])
    e2, step2 = step_parallel([1.0, 0.0])
    step1(), step2()
    np.testing.assert_array_equal(e1.positions, e2.positions)


def test_vec_env_step_none_is_a_clear_value_error() -> None:
    venv = FlockingVecEnv(n_worlds=1, seed=0, n_robots=N, scenario="open")
    venv.reset()
    with pytest.raises(ValueError, match=r"actions must be an array of shape \(num_envs, 2\)"):
        venv.step(None)
    with pytest.raises(ValueError, match="dtype bool"):
        venv.step(np.zeros((N, 2), dtype=bool))
    with pytest.raises(ValueError, match=r"got 2 actions"):
        venv.step([np.zeros(2)] * 2)
    venv.step(np.zeros((N, 2)))  # nothing was left half-done
    assert venv.get_attr("t", indices=0) == [1]


# ---- start positions ------------------------------------------------------------------

GOOD = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
POSITIONS: list[tuple[str, Any, str | None]] = [
    ("float64", GOOD, None),
    ("int list", [[0, 0], [1, 0], [0, 1]], None),
    ("float32", GOOD.astype(np.float32), None),
    ("huge int in range", [[0, 0], [1, 0], [0, 10**5]], None),
    ("complex", GOOD + 0j, "real numbers"),
    ("complex with imaginary part", GOOD + 1j, "real numbers"),
    ("bool", np.array([[0, 0], [1, 0], [0, 1]], dtype=bool), "real numbers"),
    ("bool in a list", [[0.0, 0.0], [True, 0.0], [0.0, 1.0]], "real numbers"),
    ("str", "here", "numeric"),
    ("object with None", [[0.0, 0.0], [None, 0.0], [0.0, 1.0]], "NoneType"),
    ("near 1e200", GOOD * 1e200, "coordinate_limit, 1e9·d_u"),
    ("just past the limit", GOOD * (POSITION_LIMIT * 1.001), "robot 1 is at"),
    ("int beyond float64", [[0, 0], [10**400, 0], [0, 1]], "real numbers"),
    ("ragged", [[0.0, 0.0], [1.0], [0.0, 1.0]], "real numbers"),
]


def reset_parallel(p: Any) -> Callable[[], Any]:
    env = flocking_v0.parallel_env(n_robots=N, scenario="open")
    return lambda: env.reset(seed=0, options={"positions": p})


def reset_vec(p: Any) -> Callable[[], Any]:
    venv = FlockingVecEnv(n_worlds=2, seed=0, n_robots=N, scenario="open")
    return lambda: (venv.set_options({"positions": p}), venv.reset())


@pytest.mark.parametrize(("case", "p", "match"), POSITIONS, ids=[c[0] for c in POSITIONS])
@pytest.mark.parametrize("reset", [reset_parallel, reset_vec], ids=["parallel", "vec"])
def test_both_adapters_accept_and_refuse_the_same_positions(
    reset: Callable[[Any], Callable[[], Any]], case: str, p: Any, match: str | None
) -> None:
    """Faults 5 and 7: complex, bool and object starts are refused, not truncated; starts
    are bounded so the maths stays finite."""
    call = reset(p)
    if match is None:
        call()
    else:
        with pytest.raises(ValueError, match=match):
            call()


def test_the_position_limit_scales_with_d_u_and_keeps_the_maths_finite() -> None:
    far = np.array([[-POSITION_LIMIT, -POSITION_LIMIT], [POSITION_LIMIT, POSITION_LIMIT], [0, 0]])
    env = flocking_v0.parallel_env(n_robots=N, scenario="open", max_cycles=3)
    env.reset(seed=0, options={"positions": far})
    for _ in range(3):
        obs, rewards, *_ = env.step({a: np.array([1.0, 1.0]) for a in env.agents})
        assert all(np.isfinite(o).all() for o in obs.values())
        assert np.isfinite(list(rewards.values())).all()
    metrics = env.metrics()  # 1e200 made scipy overflow here
    assert np.isfinite(metrics["min_pair_distance"]) and metrics["min_pair_distance"] > 1e9
    assert np.isfinite(env.state()).all()
    with pytest.raises(ValueError, match="within"):
        env.reset(options={"positions": 2 * far})
    env2 = flocking_v0.parallel_env(n_robots=N, scenario="open", d_u=2.0)
    env2.reset(options={"positions": 2 * far})  # within 1e9 · d_u for d_u = 2


# ---- reset first ----------------------------------------------------------------------

READERS: list[tuple[str, Callable[[FlockingEnv], Any]]] = [
    ("metrics", lambda e: e.metrics()),
    ("state", lambda e: e.state()),
    ("positions", lambda e: e.positions),
    ("render_spec", lambda e: e.render_spec()),
    ("render", lambda e: e.render()),
    ("step", lambda e: e.step({a: np.zeros(2) for a in e.agents})),
]


@pytest.mark.parametrize(("name", "read"), READERS, ids=[r[0] for r in READERS])
def test_reading_the_world_before_reset_raises(name: str, read: Callable) -> None:
    """Fault 12: no values of an all-zero world that was never started."""
    env = flocking_v0.parallel_env(**KW2)
    with pytest.raises(RuntimeError, match="before reset"):
        read(env)
    env.reset(seed=0)
    if name != "step":
        read(env)


def test_the_vec_env_raises_before_reset_too() -> None:
    venv = FlockingVecEnv(n_worlds=2, seed=0, **KW2)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.env_method("metrics")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.get_attr("positions")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((venv.num_envs, 2)))
    assert venv.get_attr("t") == [0] * 4  # the step count is no reading of the world
    venv.reset()
    assert len(venv.env_method("metrics")) == 4


# ---- truncation -----------------------------------------------------------------------


def test_the_world_truncates_and_then_refuses_to_step() -> None:
    env = flocking_v0.parallel_env(n_robots=2, scenario="open", max_cycles=2)
    env.reset(seed=0)
    world = env.world
    zeros = np.zeros((2, 2))
    first = world.step(zeros)
    assert isinstance(first, StepResult) and first.truncated is False
    assert world.step(zeros).truncated is True
    assert not hasattr(first, "active")  # set and never read: gone
    with pytest.raises(RuntimeError, match="after the episode ended"):
        world.step(zeros)
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({})
    env.metrics()  # the final state can still be read
    env.reset()
    assert world.step(zeros).truncated is False


def test_both_adapters_read_reset_options_by_one_rule() -> None:
    """A non-mapping is refused by both, naming ``options``; an unknown key is named (with
    its closest known spelling) and ignored by both."""
    env = flocking_v0.parallel_env(n_robots=3, scenario="open")
    venv = FlockingVecEnv(n_worlds=1, n_robots=3, scenario="open")
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=[1, 2])
    with pytest.raises(ValueError, match="options must be a dict"):
        venv.set_options([[1, 2]])
    with pytest.warns(UserWarning, match=r"\['position'\] \(did you mean 'positions'\?\)"):
        env.reset(seed=0, options={"position": None})
    with pytest.warns(UserWarning, match=r"\['position'\] \(did you mean 'positions'\?\)"):
        venv.set_options({"position": None})
