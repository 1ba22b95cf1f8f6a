"""Issue 23, classes 4, 9, 10 and 11(a), and issue 22 item 5 (n_neighbors="all"): the env's
own surfaces, each test failing on the code before its fix."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial import cKDTree

from swarm_env import flocking_v0
from swarm_env import metrics as M
from swarm_env.episode import run_episode
from swarm_env.params import MEMORY_LIMIT_ENV, FlockingParams, memory_limit
from swarm_env.world import FlockingWorld
from training.sb3.vec_env import FlockingVecEnv

SQRT3 = math.sqrt(3.0)


def zero_policy(env: Any) -> Any:
    return lambda obs: {a: np.zeros(2) for a in obs}


def hex_patch(radius: int) -> np.ndarray:
    grid = np.meshgrid(np.arange(-radius, radius + 1), np.arange(-radius, radius + 1))
    a, b = grid[0].ravel(), grid[1].ravel()
    keep = np.abs(a + b) <= radius
    return np.column_stack([a[keep] + 0.5 * b[keep], b[keep] * SQRT3 / 2])


# ---- class 4: SWARM_ENV_MEMORY_LIMIT ---------------------------------------------------------
BAD_LIMITS = ["inf", "-inf", "1e400", "nan", "-5", "-1e9", "0", "0.5", "", "lots", "8 GB"]


@pytest.mark.parametrize("text", BAD_LIMITS)
def test_a_bad_memory_limit_is_one_value_error_naming_the_variable(
    text: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(MEMORY_LIMIT_ENV, text)
    for build in (memory_limit, FlockingParams, lambda: flocking_v0.parallel_env(n_robots=5)):
        with pytest.raises(ValueError, match=f"^{MEMORY_LIMIT_ENV} must be a number of bytes"):
            build()


@pytest.mark.parametrize("text", ["1", "8e9", "1.5e9", " 4000000000 ", "1e300"])
def test_a_good_memory_limit_is_read_as_bytes(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(MEMORY_LIMIT_ENV, text)
    assert memory_limit() == int(float(text))
    if float(text) >= 1e9:
        FlockingParams()
    else:
        with pytest.raises(ValueError, match="more than the limit"):
            FlockingParams()


@pytest.mark.parametrize("text", ["inf", "-5", "1e400"])
def test_the_cli_prints_one_line_and_exits_2_for_a_bad_memory_limit(
    text: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from swarm_env.cli import main

    monkeypatch.setenv(MEMORY_LIMIT_ENV, text)
    out = tmp_path / "run"
    code = main(["run", "--max-cycles", "2", "--video", "none", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"swarm-env run: {MEMORY_LIMIT_ENV} must be")
    assert not out.exists()


# ---- class 9: splits and merges are not robot deaths ----------------------------------------
@pytest.mark.parametrize("mode", ["obstacle", "vanish"])
def test_failures_under_the_zero_policy_give_no_splits_or_merges(mode: str) -> None:
    kwargs = {"scenario": "open", "n_robots": 60, "max_cycles": 120, "failure_rate": 0.02}
    kwargs["failed_robots"] = mode
    changed = 0
    for seed in (0, 1):
        rec, _ = run_episode(kwargs, seed, zero_policy)
        s = rec.summary()
        assert (s["splits"], s["merges"], s["raw_splits"], s["raw_merges"]) == (0, 0, 0, 0)
        # Nobody moved, so every change of the live count is a failure's...
        assert len(set(rec.n_components_motion)) == 1
        changed += sum(M.split_merge_events(rec.n_components))
        # ... and the count of swarms there are still reads them.
        assert s["final_n_components"] == rec.n_components[-1]
    assert changed > 0  # the deaths did change the count: the old definition counted them


def test_failures_recorded_sparsely_give_no_events_either() -> None:
    kwargs = {"scenario": "open", "n_robots": 60, "max_cycles": 120, "failure_rate": 0.03}
    rec, _ = run_episode(kwargs, 2, zero_policy, record_every=7)
    s = rec.summary()
    assert (s["splits"], s["merges"], s["raw_splits"], s["raw_merges"]) == (0, 0, 0, 0)


def test_without_failures_the_motion_count_is_the_count() -> None:
    rec, _ = run_episode({"scenario": "open", "n_robots": 30, "max_cycles": 20}, 0, zero_policy)
    assert rec.n_components_motion == rec.n_components
    assert not any(rec.failure_swarm_changes)


def _two_blocks() -> np.ndarray:
    """A block of triangular lattice, 8 robots wide and 6 rows deep along G: its rear and
    front halves (3 rows each) are held together by 15 bonds at d_u."""
    rows, cols = np.meshgrid(np.arange(6), np.arange(8), indexing="ij")
    x = (cols + 0.5 * (rows % 2)).ravel().astype(float)
    along = (rows * SQRT3 / 2).ravel()
    g = np.asarray(FlockingParams(scenario="open").scenario.goal, dtype=float)
    g = g / np.hypot(*g)
    side = np.array([g[1], -g[0]])
    return np.outer(x, side) + np.outer(along, g)


def _pull_apart(env: Any) -> Any:
    """The front half (along G, at the start) moves forward at full speed, the rear half
    back."""
    g = np.asarray(env.unwrapped.params.scenario.goal, dtype=float)
    names = env.possible_agents
    front: list[np.ndarray] = []  # decided at the first call: the factory runs before reset

    def act(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not front:
            ahead = env.unwrapped.world.start_positions @ g
            front.append(ahead > ahead.mean())
        return {a: np.array([1.0 if front[0][names.index(a)] else -1.0, 0.0]) for a in obs}

    return act


@pytest.mark.parametrize("mode", ["obstacle", "vanish"])
def test_a_real_split_still_counts_with_failures_on(mode: str) -> None:
    pos = _two_blocks()
    assert M.n_components(pos, FlockingParams().link_distance) == 1
    kwargs = {"scenario": "open", "n_robots": 48, "max_cycles": 40, "failure_rate": 0.004}
    kwargs["failed_robots"] = mode
    for seed in (0, 1, 2):
        rec, _ = run_episode(kwargs, seed, _pull_apart, positions=pos)
        s = rec.summary()
        assert (s["splits"], s["merges"]) == (1, 0), seed
        assert (s["raw_splits"], s["raw_merges"]) == (1, 0), seed
    # Robots did fail in those episodes (seed 0 replayed).
    env = flocking_v0.parallel_env(**kwargs)
    obs, _ = env.reset(seed=0, options={"positions": pos})
    act = _pull_apart(env)
    while env.agents:
        obs, *_ = env.step(act(obs))
    assert env.unwrapped.metrics()["n_failed"] > 0
    rec, _ = run_episode({**kwargs, "failure_rate": 0.0}, 0, _pull_apart, positions=pos)
    assert (rec.summary()["splits"], rec.summary()["raw_splits"]) == (1, 1)


def test_a_death_that_bridged_two_groups_is_not_a_split() -> None:
    # A line of 5 robots at d_u: the middle one's failure leaves two swarms of live robots.
    pos = np.column_stack([np.arange(5.0), np.zeros(5)])
    rec, _ = run_episode(
        {"scenario": "open", "n_robots": 5, "max_cycles": 200, "failure_rate": 0.05},
        4,
        zero_policy,
        positions=pos,
    )
    assert max(rec.n_components) >= 2  # a death split the live robots
    assert rec.summary()["splits"] == rec.summary()["raw_splits"] == 0


# ---- class 10: a failed automatic reset leaves a VecEnv that reset() recovers --------------
def _failing_plan(world: FlockingWorld) -> Any:
    def plan_reset(*args: Any, **kwargs: Any) -> Any:
        raise ValueError("could not place 20 distinct robots in the start region (test)")

    return plan_reset


def test_a_failed_automatic_reset_does_not_half_apply_the_step() -> None:
    kwargs: dict[str, Any] = {"n_robots": 20, "scenario": "open", "max_cycles": 3}
    venv = FlockingVecEnv(n_worlds=3, seed=5, **kwargs)
    twin = FlockingVecEnv(n_worlds=3, seed=5, **kwargs)
    venv.reset()
    twin.reset()
    zeros = np.zeros((venv.num_envs, 2))
    for _ in range(2):
        venv.step(zeros)
        twin.step(zeros)
    venv.worlds[1].plan_reset = _failing_plan(venv.worlds[1])  # type: ignore[method-assign]
    with pytest.raises(ValueError, match="could not place") as info:
        venv.step(zeros)  # every world truncates at step 3: world 1 cannot restart
    # Every world took the step, none was reset: no world is ahead of another.
    assert [w.t for w in venv.worlds] == [3, 3, 3]
    assert "the automatic reset of world 1 failed" in str(info.value)
    assert not any(w.running for w in venv.worlds)
    # The next step is refused before any world moves, and says what to do.
    positions = [w.positions.copy() for w in venv.worlds]
    with pytest.raises(RuntimeError, match=r"automatic reset of world 1 failed.*call reset\(\)"):
        venv.step(zeros)
    for w, p in zip(venv.worlds, positions, strict=True):
        np.testing.assert_array_equal(w.positions, p)
    # reset() recovers; the other worlds' draws were given back, so world 0 and world 2
    # start exactly where the automatic reset of a VecEnv without the failure put them.
    del venv.worlds[1].plan_reset
    obs = venv.reset()
    twin_obs, *_ = twin.step(zeros)
    n = 20
    for k in (0, 2):
        np.testing.assert_array_equal(obs[k * n : (k + 1) * n], twin_obs[k * n : (k + 1) * n])
        np.testing.assert_array_equal(venv.worlds[k].positions, twin.worlds[k].positions)
    venv.step(zeros)  # and steps again
    assert [w.t for w in venv.worlds] == [1, 1, 1]


def test_without_failures_automatic_resets_are_what_they_were() -> None:
    # The worlds replay the PettingZoo env across an automatic reset, bit for bit.
    kwargs: dict[str, Any] = {"n_robots": 12, "scenario": "open", "max_cycles": 4}
    venv = FlockingVecEnv(n_worlds=2, seed=9, **kwargs)
    venv.reset()
    rng = np.random.default_rng(0)
    envs = [flocking_v0.parallel_env(**kwargs) for _ in range(2)]
    for w, env in enumerate(envs):
        env.reset(seed=9 + w)
    for t in range(10):
        actions = rng.uniform(-1, 1, (24, 2))
        obs, *_ = venv.step(actions)
        for w, env in enumerate(envs):
            if not env.agents:
                want, _ = env.reset()
            else:
                want, *_ = env.step(dict(zip(env.agents, actions[w * 12 : (w + 1) * 12])))
                if not env.agents:
                    want, _ = env.reset()
            got = obs[w * 12 : (w + 1) * 12]
            np.testing.assert_array_equal(got, np.stack(list(want.values())), err_msg=str(t))


# ---- class 11(a): a failed robot's action is ignored by both adapters ------------------------
FAIL_KW: dict[str, Any] = {
    "n_robots": 10,
    "scenario": "open",
    "max_cycles": 50,
    "failure_rate": 0.2,
}


def _some_failed_env() -> tuple[Any, dict[str, np.ndarray]]:
    env = flocking_v0.parallel_env(**FAIL_KW)
    obs, _ = env.reset(seed=3)
    while len(env.agents) == 10:
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    return env, obs


@pytest.mark.parametrize("junk", [math.nan, math.inf, -math.inf])
def test_a_non_finite_action_in_a_frozen_row_is_ignored_by_both_adapters(junk: float) -> None:
    env, _ = _some_failed_env()
    dead = [a for a in env.possible_agents if a not in env.agents]
    # PettingZoo: the failed agent's action is ignored.
    env.step({**{a: np.zeros(2) for a in env.agents}, dead[0]: np.array([junk, 0.0])})
    # The VecEnv, in the same state: the frozen row's action is ignored as well.
    venv = FlockingVecEnv(n_worlds=1, seed=3, **FAIL_KW)
    venv.reset()
    while venv.worlds[0].all_alive:
        venv.step(np.zeros((10, 2)))
    frozen = int(np.flatnonzero(~venv.worlds[0].alive)[0])
    actions = np.zeros((10, 2))
    actions[frozen] = [junk, junk]
    obs, rewards, *_ = venv.step(actions)
    assert np.isfinite(obs).all() and np.isfinite(rewards).all()
    # A live row's NaN is still refused by both, naming the robot, and changes nothing.
    live = int(np.flatnonzero(venv.worlds[0].alive)[0])
    actions[live] = [junk, 0.0]
    t = venv.worlds[0].t
    with pytest.raises(ValueError, match=rf"action of sub-env {live} \(world 0, robot {live}\)"):
        venv.step(actions)
    assert venv.worlds[0].t == t
    with pytest.raises(ValueError, match=f"action of {env.agents[0]} is not finite"):
        env.step({**{a: np.zeros(2) for a in env.agents}, env.agents[0]: np.array([junk, 0])})


def test_the_vec_env_replays_the_parallel_env_with_junk_in_the_frozen_rows() -> None:
    env = flocking_v0.parallel_env(**FAIL_KW)
    want, _ = env.reset(seed=4)
    venv = FlockingVecEnv(n_worlds=1, seed=4, **FAIL_KW)
    got = venv.reset()
    rng = np.random.default_rng(1)
    for _ in range(12):
        if not env.agents:
            break
        actions = rng.uniform(-1, 1, (10, 2))
        alive = venv.worlds[0].alive.copy()
        actions_v = actions.copy()
        actions_v[~alive] = math.nan  # junk where a robot is dead
        got, *_ = venv.step(actions_v)
        live = [a for a in env.agents]
        junk = {a: np.array([math.nan, 1.0]) for a in env.possible_agents if a not in live}
        idx = [env.possible_agents.index(a) for a in live]
        want, *_ = env.step({**dict(zip(live, actions[idx])), **junk})
        for a, o in want.items():
            i = env.possible_agents.index(a)
            if a in env.agents:
                np.testing.assert_array_equal(got[i], o)
    assert venv.worlds[0].failed_count > 0


def test_a_list_with_junk_objects_in_frozen_rows_is_accepted_as_by_pettingzoo() -> None:
    from swarm_env.inputs import as_actions

    live = np.array([True, False, True])
    got = as_actions([[0.5, 0.0], "junk", (0, 1)], 3, str, "(3, 2)", live)
    np.testing.assert_array_equal(got, [[0.5, 0.0], [0.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="action of 2 must be real numbers"):
        as_actions([[0.5, 0.0], "junk", "bad"], 3, str, "(3, 2)", live)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 2\)"):
        as_actions(np.zeros((2, 2)), 3, str, "(3, 2)", live)
    nan_rows = np.array([[0.1, 0.2], [math.nan, 0.0], [0.3, 0.4]])
    np.testing.assert_array_equal(
        as_actions(nan_rows, 3, str, "(3, 2)", live), [[0.1, 0.2], [0, 0], [0.3, 0.4]]
    )
    with pytest.raises(ValueError, match="action of 1 is not finite"):
        as_actions(nan_rows, 3, str, "(3, 2)")


# ---- issue 22 item 5: n_neighbors="all" ------------------------------------------------------
def test_n_neighbors_all_is_n_minus_one_fixed_at_construction() -> None:
    p = FlockingParams(n_robots=100, n_neighbors="all")
    assert p.n_neighbors == 99 and p.n_neighbors_spec == "all"
    assert p.obs_dim == 2 + 3 * 99 + 32
    assert "n_neighbors='all' (K=99)" in repr(p)
    assert p.replace(n_robots=40).n_neighbors == 39  # derived again
    assert p.replace(n_neighbors=8).n_neighbors_spec == 8
    assert FlockingParams(n_robots=2, n_neighbors="all").n_neighbors == 2  # at least 2
    assert FlockingParams(n_neighbors=16).n_neighbors_spec == 16
    assert "n_neighbors=16," in repr(FlockingParams())
    env = flocking_v0.parallel_env(n_robots=30, n_neighbors="all")
    assert env.observation_space("robot_0").shape == (2 + 3 * 29 + 32,)


@pytest.mark.parametrize(
    ("value", "hint"),
    [("All", "did you mean 'all'"), ("al", "did you mean 'all'"), ("every", ""), ("16", "")],
)
def test_other_strings_are_refused_with_a_suggestion(value: str, hint: str) -> None:
    with pytest.raises(ValueError, match="n_neighbors must be an int in") as info:
        FlockingParams(n_neighbors=value)
    assert hint in str(info.value)


def test_all_beyond_the_cap_is_refused() -> None:
    with pytest.raises(ValueError, match="n_neighbors='all' means K = n_robots − 1 = 4999"):
        FlockingParams(n_robots=5000, n_neighbors="all")


def test_with_all_every_robot_within_sb_is_observed() -> None:
    pos = hex_patch(4)[:60]  # a dense 60-robot patch: ~40 robots within SB of the centre
    sb = FlockingParams().sensing_radius
    tree = cKDTree(pos)
    within = np.array([len(tree.query_ball_point(p, sb * (1 + 1e-9))) - 1 for p in pos])
    assert within.max() > 16  # the 16 nearest miss some
    for k, expect in ((16, np.minimum(within, 16)), ("all", within)):
        env = flocking_v0.parallel_env(n_robots=60, scenario="open", n_neighbors=k)
        obs, _ = env.reset(seed=0, options={"positions": pos})
        layout = env.unwrapped.layout
        for i, a in enumerate(env.possible_agents):
            mask = obs[a][layout.neighbor_mask]
            assert mask.sum() == expect[i], (k, i)
        if k == "all":
            for i, a in enumerate(env.possible_agents):
                xy = obs[a][layout.neighbors].reshape(-1, 2)[obs[a][layout.neighbor_mask] > 0]
                d, _ = tree.query(pos[i], k=within[i] + 1)
                np.testing.assert_allclose(np.sort(np.hypot(*xy.T)), d[1:], atol=1e-5)
