"""Property tests with Hypothesis: random valid configs and random action sequences.

Each test draws a world configuration (robots, scenario, frame, activation, K, L, d_u,
sensing radius, episode length), a seed, a sequence of finite actions, some far out of the
action box (they are clipped), and for half the cases start positions crowded around the
obstacles (the first ``reset`` takes them as its ``positions`` option), and checks a
property that must hold for every one of them, through the public API only:

- observations lie in the observation space, are float32 and finite; rewards, reward
  terms and the state are finite; no robot is strictly inside an obstacle after any step;
- the same seed and actions replay bit for bit, in a fresh env and in the same env;
- the AEC env (``flocking_v0.env``) gives what the parallel env gives;
- world 0 of ``training.sb3.vec_env.FlockingVecEnv`` replays the parallel env with the same
  seed, automatic resets included;
- the rule policy (``baselines.LeeChongPolicy``) treats robots alike: permuting the order
  of the observations permutes the actions the same way, bit for bit.

Each of these properties runs a second time with the robustness options on (the tests
named ``..._robust``): ``cases(robust=True)`` adds a draw of ``robustness()``, in which each
of observation noise (σ or a (σ_range, σ_bearing) pair), action noise, the sensing-radius
spread and robot failures (both ``failed_robots`` modes, rates up to 1) is on in some
cases and off in others, all of them together in about half. There the properties are
the ones the failure contract allows (``FlockingEnv``'s Robustness section and
``training.sb3.vec_env``'s module docstring): a failed agent appears in its step's dicts with
``termination`` True, never also truncated, then is gone from ``agents`` until a reset, and
never moves again; an episode whose robots all failed is over (``step`` raises until
``reset``, and the rollout resets and goes on); the checks of space, finiteness and
obstacles hold for what is live; ``metrics()`` scores the live robots only; the noise and
the failures replay bit for bit from the seed, an action given for a failed agent (NaN,
even) is ignored; the AEC env's dead steps retire exactly the agents the parallel env
ended; a VecEnv world keeps a failed robot's row frozen at zeros until its world resets.

The default number of examples keeps this file short; set ``SWARM_ENV_HYPOTHESIS_EXAMPLES``
to run more (``SWARM_ENV_HYPOTHESIS_EXAMPLES=2000 python -m pytest
tests/test_hypothesis_properties.py``). The tests marked slow run the rollout invariants,
without and with the robustness options, on bigger swarms and longer episodes.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from baselines import LeeChongPolicy
from swarm_env import SCENARIOS, flocking_v0
from swarm_env.env import FlockingEnv
from swarm_env.params import (
    ACTION_NOISE_MAX,
    FAILED_ROBOTS,
    OBS_NOISE_BEARING_MAX,
    OBS_NOISE_RANGE_MAX,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = int(os.environ.get("SWARM_ENV_HYPOTHESIS_EXAMPLES", "25"))
# deadline=None: a step's time depends on the machine's load, never on the property.
# database=None: nothing written into the work tree; a failure prints its example.
PROPERTY = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@dataclass(frozen=True)
class Case:
    """One drawn world configuration, its seed and its action sequence."""

    kwargs: dict[str, Any]
    seed: int
    actions: list[np.ndarray]  # one (n_robots, 2) float64 array per step
    positions: np.ndarray | None  # start positions for the first reset, or None: sampled

    @property
    def n(self) -> int:
        return int(self.kwargs["n_robots"])

    @property
    def options(self) -> dict[str, Any] | None:
        return None if self.positions is None else {"positions": self.positions}


# Finite action components: mostly inside the box, some beyond it, some absurdly far.
COMPONENT = st.one_of(
    st.floats(-1.0, 1.0),
    st.floats(-3.0, 3.0),
    st.floats(-1e300, 1e300),
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 5e-324, 1e-300]),
)


@st.composite
def configs(draw: st.DrawFn, max_robots: int = 12, max_cycles: int = 12) -> dict[str, Any]:
    """Keyword arguments of ``flocking_v0.parallel_env`` within sane ranges."""
    d_u = draw(st.floats(0.25, 4.0))
    return {
        "n_robots": draw(st.integers(1, max_robots)),
        "scenario": draw(st.sampled_from(sorted(SCENARIOS))),
        "frame": draw(st.sampled_from(["goal", "random"])),
        "activation": draw(st.sampled_from(["synchronous", "asynchronous"])),
        "n_neighbors": draw(st.integers(2, 10)),
        "n_lidar_rays": draw(st.integers(4, 24)),
        "d_u": d_u,
        "sensing_radius": draw(st.floats(1.5, 6.0)) * d_u,
        "max_cycles": draw(st.integers(1, max_cycles)),
    }


# The robustness options when on (strictly above their "off" value 0).
# obs_noise as σ, or as (σ_range, σ_bearing): one of them 0 at times, never both.
OBS_NOISE_PAIR = st.tuples(
    st.floats(0.0, OBS_NOISE_RANGE_MAX), st.floats(0.0, OBS_NOISE_BEARING_MAX)
)
OBS_NOISE = st.one_of(
    st.floats(0.0, OBS_NOISE_RANGE_MAX, exclude_min=True), OBS_NOISE_PAIR.filter(any)
)
ACTION_NOISE = st.one_of(
    st.floats(0.0, 1.0, exclude_min=True), st.floats(0.0, ACTION_NOISE_MAX, exclude_min=True)
)
SPREAD = st.floats(0.0, 1.0, exclude_min=True, exclude_max=True)
# Rates of 0.1 to 0.3 fail most robots of a 12-step case at one step or another; rates up
# to 1 fail many at once (or, tiny, hardly any); 1 fails every robot in the first step.
FAILURE_RATE = st.one_of(st.floats(0.1, 0.3), st.floats(0.0, 1.0, exclude_min=True), st.just(1.0))
ROBUSTNESS = {
    "obs_noise": OBS_NOISE,
    "action_noise": ACTION_NOISE,
    "sensing_radius_spread": SPREAD,
    "failure_rate": FAILURE_RATE,
}


@st.composite
def robustness(draw: st.DrawFn) -> dict[str, Any]:
    """Keyword arguments of the robustness options: all four on together in about half the
    draws; otherwise each on or off by itself (off: left out, or given as 0). The
    ``failed_robots`` mode is always drawn (it does nothing without failures)."""
    together = draw(st.booleans())
    kwargs: dict[str, Any] = {}
    for name, values in ROBUSTNESS.items():
        if together or draw(st.booleans()):
            kwargs[name] = draw(values)
        elif draw(st.booleans()):
            kwargs[name] = 0.0
    kwargs["failed_robots"] = draw(st.sampled_from(FAILED_ROBOTS))
    return kwargs


@st.composite
def cases(
    draw: st.DrawFn, max_robots: int = 12, max_cycles: int = 12, robust: bool = False
) -> Case:
    """A config, a seed and up to ``max_cycles + 3`` steps of actions (past a truncation);
    with ``robust``, the config's robustness options are drawn too (``robustness``)."""
    kwargs = draw(configs(max_robots, max_cycles))
    if robust:
        kwargs.update(draw(robustness()))
    n = kwargs["n_robots"]
    steps = draw(st.integers(1, kwargs["max_cycles"] + 3))
    flat = st.lists(COMPONENT, min_size=2 * n, max_size=2 * n)
    actions = [np.array(draw(flat), dtype=np.float64).reshape(n, 2) for _ in range(steps)]
    positions = None
    if draw(st.booleans()):
        positions = near_obstacles(kwargs, np.random.default_rng(draw(st.integers(0, 2**32 - 1))))
    return Case(kwargs, draw(st.integers(0, 2**32 - 1)), actions, positions)


def near_obstacles(kwargs: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
    """Distinct start positions outside the obstacles but close to them (within d_u of
    their bounding boxes), where the moves are cut and the moving block pushes robots."""
    env = flocking_v0.parallel_env(**kwargs)
    env.reset(seed=0)
    field = env.unwrapped.world.field
    n, d_u = kwargs["n_robots"], kwargs["d_u"]
    boxes = [(p.min(axis=0) - d_u, p.max(axis=0) + d_u) for p in env.unwrapped.obstacles]
    if not boxes:  # no obstacle: a crowded square
        boxes = [(np.full(2, -d_u * np.sqrt(n)), np.full(2, d_u * np.sqrt(n)))]
    chosen = np.empty((0, 2))
    while len(chosen) < n:
        lo, hi = boxes[rng.integers(len(boxes))]
        points = rng.uniform(lo, hi, (n, 2))
        chosen = np.unique(np.vstack([chosen, points[~field.contains(points)]]), axis=0)
    return rng.permutation(chosen)[:n]


def as_dict(env: FlockingEnv, actions: np.ndarray) -> dict[str, np.ndarray]:
    return dict(zip(env.agents, actions))


def check_observations(env: FlockingEnv, obs: dict[str, np.ndarray]) -> None:
    assert list(obs) == env.agents
    for agent, o in obs.items():
        space = env.observation_space(agent)
        assert o.dtype == np.float32, (agent, o.dtype)
        assert np.isfinite(o).all(), (agent, o)
        assert space.contains(o), (agent, o, space)


def check_world(env: FlockingEnv) -> None:
    world = env.unwrapped.world
    assert np.isfinite(world.positions).all()
    assert np.isfinite(env.state()).all()
    inside = world.field.contains(world.positions)
    assert not inside.any(), (world.t, np.flatnonzero(inside), world.positions[inside])


def rollout_invariants(case: Case) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    obs, infos = env.reset(seed=case.seed, options=case.options)
    check_observations(env, obs)
    check_world(env)
    for actions in case.actions:
        if not env.agents:  # truncated: go on with the env's own generator
            obs, _ = env.reset()
            check_observations(env, obs)
            check_world(env)
        obs, rewards, terms, truncs, infos = env.step(as_dict(env, actions))
        if env.agents:
            check_observations(env, obs)
        else:  # the last step returns every agent's final observation
            assert all(truncs.values()) and set(obs) == set(env.possible_agents)
        assert not any(terms.values())
        assert all(np.isfinite(r) for r in rewards.values()), rewards
        for agent, info in infos.items():
            assert all(np.isfinite(v) for v in info.values()), (agent, info)
        check_world(env)


@PROPERTY
@given(cases())
def test_rollouts_stay_in_space_finite_and_out_of_obstacles(case: Case) -> None:
    rollout_invariants(case)


@pytest.mark.slow
@settings(PROPERTY, max_examples=max(EXAMPLES, 100))
@given(cases(max_robots=60, max_cycles=80))
def test_rollouts_stay_in_space_finite_and_out_of_obstacles_big(case: Case) -> None:
    rollout_invariants(case)


def trace(env: FlockingEnv, case: Case, seed: int | None) -> list[bytes]:
    """Everything observable of a rollout, as bytes: equal bytes mean bit-identical."""
    obs, _ = env.reset(seed=seed, options=case.options)
    out = [np.stack(list(obs.values())).tobytes(), env.unwrapped.positions.tobytes()]
    for actions in case.actions:
        if not env.agents:
            obs, _ = env.reset()
            out.append(np.stack(list(obs.values())).tobytes())
        obs, rewards, *_ = env.step(as_dict(env, actions))
        out += [
            np.stack(list(obs.values())).tobytes(),
            np.array(list(rewards.values()), dtype=np.float64).tobytes(),
            env.unwrapped.positions.tobytes(),
            env.state().tobytes(),
        ]
    return out


@PROPERTY
@given(cases())
def test_same_seed_and_actions_replay_bit_for_bit(case: Case) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    first = trace(env, case, case.seed)
    assert trace(flocking_v0.parallel_env(**case.kwargs), case, case.seed) == first
    assert trace(env, case, case.seed) == first  # the same env, seeded again


@PROPERTY
@given(cases())
def test_aec_env_gives_what_the_parallel_env_gives(case: Case) -> None:
    par = flocking_v0.parallel_env(**case.kwargs)
    aec = flocking_v0.env(**case.kwargs)
    pobs, _ = par.reset(seed=case.seed, options=case.options)
    aec.reset(seed=case.seed, options=case.options)
    for agent in par.agents:
        np.testing.assert_array_equal(aec.observe(agent), pobs[agent])
    for actions in case.actions:
        agents = list(par.agents)
        for agent, action in zip(agents, actions):
            assert aec.agent_selection == agent
            aec.step(action)
        pobs, prewards, _, ptruncs, _ = par.step(as_dict(par, actions))
        for agent in agents:
            np.testing.assert_array_equal(aec.observe(agent), pobs[agent])
            assert aec.rewards[agent] == prewards[agent]
            assert aec.truncations[agent] == ptruncs[agent]
            assert not aec.terminations[agent]
        np.testing.assert_array_equal(aec.state(), par.state())
        if not par.agents:
            break


@PROPERTY
@given(cases(), st.integers(1, 3))
def test_vec_env_world_0_replays_the_parallel_env(case: Case, n_worlds: int) -> None:
    vec_env = pytest.importorskip("training.sb3.vec_env")
    venv = vec_env.FlockingVecEnv(n_worlds=n_worlds, seed=case.seed, **case.kwargs)
    par = flocking_v0.parallel_env(**case.kwargs)
    n = case.n
    pobs, _ = par.reset(seed=case.seed, options=case.options)
    venv.set_options(case.options)  # one dict for every world
    vobs = venv.reset()
    assert vobs.shape == (n_worlds * n, par.unwrapped.params.obs_dim)
    np.testing.assert_array_equal(vobs[:n], np.stack(list(pobs.values())))
    for actions in case.actions:
        # The other worlds get other actions: world 0 must not depend on them.
        batch = np.concatenate([actions] + [actions[::-1] * -0.5] * (n_worlds - 1))
        vobs, vrewards, dones, infos = venv.step(batch)
        pobs, prewards, _, ptruncs, _ = par.step(as_dict(par, actions))
        pstack = np.stack(list(pobs.values()))
        np.testing.assert_array_equal(
            vrewards[:n], np.array(list(prewards.values()), dtype=np.float32)
        )
        assert dones[:n].tolist() == list(ptruncs.values())
        if par.agents:
            np.testing.assert_array_equal(vobs[:n], pstack)
        else:  # the VecEnv reset world 0 at once, continuing its generator
            for i in range(n):
                assert infos[i]["TimeLimit.truncated"]
                np.testing.assert_array_equal(infos[i]["terminal_observation"], pstack[i])
            pobs, _ = par.reset()
            np.testing.assert_array_equal(vobs[:n], np.stack(list(pobs.values())))
        np.testing.assert_array_equal(venv.envs[0].positions, par.unwrapped.positions)


def check_permutation(
    policy: LeeChongPolicy, obs: dict[str, np.ndarray], agents: list[str], random: Any
) -> None:
    """Permuting the rows of the batch permutes the actions and behaviour codes bit for bit,
    and the dict form, keys in another order, gives each agent its own action."""
    batch = np.stack(list(obs.values()))
    perm = np.array(random.sample(range(len(batch)), len(batch)))
    acts = policy.act(batch)
    codes = policy.last_behavior.copy()
    np.testing.assert_array_equal(policy.act(batch[perm]), acts[perm])
    np.testing.assert_array_equal(policy.last_behavior, codes[perm])
    keys = [agents[i] for i in perm]
    shuffled = policy({k: obs[k] for k in keys})
    assert list(shuffled) == keys
    for k, i in zip(keys, perm):
        np.testing.assert_array_equal(shuffled[k], acts[i])


@PROPERTY
@given(cases(max_robots=16), st.randoms(use_true_random=False))
def test_rule_policy_permutes_with_the_robots(case: Case, random: Any) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    policy = LeeChongPolicy(env)
    obs, _ = env.reset(seed=case.seed, options=case.options)
    for actions in case.actions:
        if not env.agents:
            obs, _ = env.reset()
        check_permutation(policy, obs, env.agents, random)
        # Step on the drawn actions, so that the next observations are varied.
        obs, *_ = env.step(as_dict(env, actions))


# ---- with the robustness options on ---------------------------------------------------
# Noise, spread and failures on (cases(robust=True)). With failures the agent set shrinks
# within an episode, so each property is the one the contract gives for a shrinking set.

# Metrics defined (finite) for any non-empty set of robots, and those that may be +inf
# (no pair of robots, no obstacle, a swarm of two or of collinear robots); NaN elsewhere
# means "undefined" (a ψ6 with no robot of three neighbours, a motion metric with nobody
# moving, anything of an empty set).
DEFINED_FOR_ANY_ROBOT = (
    "mean_neighbors_at_du",
    "n_components",
    "goal_progress",
    "arrival_fraction",
    "cohesion_radius",
    "velocity_mismatch",
)
MAY_BE_INFINITE = {"min_pair_distance", "min_obstacle_clearance", "largest_swarm_aspect_ratio"}


def live_actions(
    env: FlockingEnv, actions: np.ndarray, failed_too: bool = False
) -> dict[str, np.ndarray]:
    """Row ``i`` of ``actions`` (one per robot) for agent ``robot_i``, for each live agent;
    with ``failed_too`` also NaN for each failed one (which the env must ignore)."""
    by_agent = dict(zip(env.possible_agents, actions))
    if not failed_too or len(env.agents) == len(env.possible_agents):
        return {a: by_agent[a] for a in env.agents}
    live = set(env.agents)
    return {a: by_agent[a] if a in live else np.full(2, np.nan) for a in env.possible_agents}


def index_of(env: FlockingEnv, agents: list[str]) -> np.ndarray:
    return np.array([env.possible_agents.index(a) for a in agents], dtype=int)


def check_observed(env: FlockingEnv, obs: dict[str, np.ndarray], live: list[str]) -> None:
    """Every observation of a step (the agents that failed in it included) in the space,
    float32, finite, its goal slot a unit vector (exact under noise: never the zeros of a
    VecEnv's frozen row); at most as many neighbours in the mask as there are robots it can
    sense within the largest radius SB(1 + s): every other robot, or in ``"vanish"`` mode
    only the ``live`` ones."""
    p = env.unwrapped.params
    layout = env.unwrapped.layout
    positions = env.unwrapped.positions
    sensed = np.ones(len(positions), dtype=bool)
    if p.failed_robots == "vanish":
        sensed[:] = False
        sensed[index_of(env, live)] = True
    reach = p.sensing_radius_max * (1 + 1e-9)
    for agent, o in obs.items():
        assert o.dtype == np.float32, (agent, o.dtype)
        assert np.isfinite(o).all(), (agent, o)
        assert env.observation_space(agent).contains(o), (agent, o)
        goal = o[layout.goal].astype(np.float64)
        assert abs(math.hypot(goal[0], goal[1]) - 1.0) <= 1e-6, (agent, goal)
        i = env.possible_agents.index(agent)
        others = sensed.copy()
        others[i] = False
        near = np.hypot(*(positions[others] - positions[i]).T) <= reach
        assert o[layout.neighbor_mask].sum() <= near.sum(), (agent, o[layout.neighbor_mask])


def check_live_world(env: FlockingEnv, live: list[str]) -> None:
    """Finite positions and state of all N robots; no live robot inside an obstacle (a
    failed one never moves again, so a moving obstacle may pass over it)."""
    world = env.unwrapped.world
    assert world.positions.shape == (env.unwrapped.params.n_robots, 2)
    assert np.isfinite(world.positions).all()
    state = env.state()
    assert state.shape == env.unwrapped.state_space.shape and np.isfinite(state).all()
    rows = index_of(env, live)
    inside = world.field.contains(world.positions[rows]) if len(rows) else np.zeros(0, bool)
    assert not inside.any(), (world.t, rows[inside], world.positions[rows][inside])


def check_metrics(env: FlockingEnv, live: list[str], n_failed: int, t: int) -> None:
    """``metrics()`` scores the live robots only, and is finite where it is defined."""
    m = env.unwrapped.metrics()
    n = len(live)
    assert m["n_robots"] == n and len(m["neighbors_at_du"]) == n
    assert sum(m["neighbor_histogram"]) == n
    assert m["t"] == t
    if env.unwrapped.params.failure_rate > 0.0:
        assert m["n_failed"] == n_failed
    else:
        assert "n_failed" not in m
    for key, value in m.items():
        for v in value if isinstance(value, list) else [value]:
            assert isinstance(v, (int, float)) and not isinstance(v, bool), (key, v)
            assert v != -math.inf, (key, v)
            assert v != math.inf or key in MAY_BE_INFINITE, (key, v)
    if n:
        for key in DEFINED_FOR_ANY_ROBOT:
            assert math.isfinite(m[key]), (key, m[key])
        assert m["n_components"] >= 1
    # Two metrics recomputed from the live robots' positions: a dead robot counted in
    # would change them.
    pos = env.unwrapped.positions[index_of(env, live)]
    if n >= 2:
        gaps = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        closest = float(gaps[~np.eye(n, dtype=bool)].min())
        assert m["min_pair_distance"] == pytest.approx(closest, rel=1e-12, abs=1e-300)
    else:
        assert m["min_pair_distance"] == math.inf
    if n:
        radius = float(np.hypot(*(pos - pos.mean(axis=0)).T).max())
        assert m["cohesion_radius"] == pytest.approx(radius, rel=1e-9, abs=1e-12 * radius)
    else:
        assert math.isnan(m["cohesion_radius"])


def check_reset(env: FlockingEnv, obs: dict[str, np.ndarray], infos: dict[str, Any]) -> None:
    """A reset brings every agent back, with zero reward terms and no contact."""
    assert env.agents == env.possible_agents
    assert list(obs) == env.agents and list(infos) == env.agents
    for info in infos.values():
        assert not any(info.values()), info
    check_observed(env, obs, env.agents)
    check_live_world(env, env.agents)
    check_metrics(env, env.agents, 0, 0)


def robust_rollout_invariants(case: Case) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    p = env.unwrapped.params
    assert env.possible_agents == [f"robot_{i}" for i in range(case.n)]
    obs, infos = env.reset(seed=case.seed, options=case.options)
    check_reset(env, obs, infos)
    t = 0  # steps in this episode
    gone: set[str] = set()  # agents failed in this episode
    failures = 0  # in every episode of the case
    for actions in case.actions:
        if not env.agents:  # truncated, or every robot failed: over until a reset
            with pytest.raises(RuntimeError):
                env.step({})
            obs, infos = env.reset()
            check_reset(env, obs, infos)
            t, gone = 0, set()
        before = list(env.agents)
        assert not gone & set(before)  # a failed agent never comes back before a reset
        positions = env.unwrapped.positions
        obs, rewards, terms, truncs, infos = env.step(live_actions(env, actions))
        t += 1
        assert env.unwrapped.t == t
        for out in (obs, rewards, terms, truncs, infos):
            assert list(out) == before  # every agent that acted, the failing ones included
        failed = [a for a in before if terms[a]]
        survivors = [a for a in before if not terms[a]]
        truncated = t >= p.max_cycles
        for a in before:  # a failure ends an agent as a termination, never both
            assert truncs[a] == (truncated and not terms[a]), (a, terms[a], truncs[a])
        if p.failure_rate == 0.0:
            assert not failed
        elif p.failure_rate == 1.0:
            assert failed == before
        assert env.agents == ([] if truncated else survivors)
        gone.update(failed)
        failures += len(failed)
        # The failed robots (in this step or before) did not move; the live ones may have.
        dead = index_of(env, [a for a in env.possible_agents if a not in survivors])
        np.testing.assert_array_equal(env.unwrapped.positions[dead], positions[dead])
        check_observed(env, obs, survivors)
        assert all(np.isfinite(r) for r in rewards.values()), rewards
        for agent, info in infos.items():
            assert all(np.isfinite(v) for v in info.values()), (agent, info)
        check_live_world(env, survivors)
        check_metrics(env, survivors, len(gone), t)
    event(f"robust options on: {len(env.unwrapped.params.robust_options)}")
    event("some robot failed" if failures else "no robot failed")


@PROPERTY
@given(cases(robust=True))
def test_rollouts_stay_in_space_finite_and_out_of_obstacles_robust(case: Case) -> None:
    robust_rollout_invariants(case)


@pytest.mark.slow
@settings(PROPERTY, max_examples=max(EXAMPLES, 100))
@given(cases(max_robots=60, max_cycles=80, robust=True))
def test_rollouts_stay_in_space_finite_and_out_of_obstacles_big_robust(case: Case) -> None:
    robust_rollout_invariants(case)


def robust_trace(env: FlockingEnv, case: Case, seed: int | None, failed_too: bool) -> list[Any]:
    """Everything observable of a rollout with failures: agent lists, the five dicts (as
    bytes), positions, state and the final metrics; equal traces mean bit-identical runs."""

    def stacked(obs: dict[str, np.ndarray]) -> bytes:
        return np.stack(list(obs.values())).tobytes()

    obs, _ = env.reset(seed=seed, options=case.options)
    out: list[Any] = [list(obs), stacked(obs), env.unwrapped.positions.tobytes()]
    for actions in case.actions:
        if not env.agents:
            obs, _ = env.reset()
            out += [list(obs), stacked(obs), env.unwrapped.positions.tobytes()]
        obs, rewards, terms, truncs, infos = env.step(live_actions(env, actions, failed_too))
        out += [
            list(obs),
            stacked(obs),
            np.array(list(rewards.values()), dtype=np.float64).tobytes(),
            list(terms.values()),
            list(truncs.values()),
            np.array([list(i.values()) for i in infos.values()], dtype=np.float64).tobytes(),
            list(env.agents),
            env.unwrapped.positions.tobytes(),
            env.state().tobytes(),
        ]
    out.append(repr(env.unwrapped.metrics()))  # repr: NaN equals NaN, every bit shows
    return out


@PROPERTY
@given(cases(robust=True))
def test_same_seed_and_actions_replay_bit_for_bit_robust(case: Case) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    first = robust_trace(env, case, case.seed, failed_too=False)
    fresh = flocking_v0.parallel_env(**case.kwargs)
    assert robust_trace(fresh, case, case.seed, failed_too=False) == first
    assert robust_trace(env, case, case.seed, failed_too=False) == first  # seeded again
    # NaN actions for the failed agents, given along with the live ones: ignored.
    assert robust_trace(fresh, case, case.seed, failed_too=True) == first


@PROPERTY
@given(cases(robust=True))
def test_aec_env_gives_what_the_parallel_env_gives_robust(case: Case) -> None:
    # flocking_v0.env is PettingZoo's parallel_to_aec: after the step of the last live
    # agent it holds the parallel step's five dicts, its agents are the parallel env's
    # live agents followed by the ones that ended in the step, and each of those gets one
    # dead step (action None) that retires it; then the next live agent acts. So the AEC
    # env is compared with the parallel env at each step, then through its dead steps.
    par = flocking_v0.parallel_env(**case.kwargs)
    aec = flocking_v0.env(**case.kwargs)

    def same_start(pobs: dict[str, np.ndarray]) -> None:
        assert aec.agents == par.agents == par.possible_agents
        for agent in par.agents:
            np.testing.assert_array_equal(aec.observe(agent), pobs[agent])
            assert not aec.terminations[agent] and not aec.truncations[agent]
        np.testing.assert_array_equal(aec.state(), par.state())

    pobs, _ = par.reset(seed=case.seed, options=case.options)
    aec.reset(seed=case.seed, options=case.options)
    same_start(pobs)
    for actions in case.actions:
        if not par.agents:  # both over: both reset without a seed, their generators go on
            pobs, _ = par.reset()
            aec.reset()
            same_start(pobs)
        before = list(par.agents)
        moves = live_actions(par, actions)
        for agent in before:
            assert aec.agent_selection == agent
            aec.step(moves[agent])
        pobs, prewards, pterms, ptruncs, pinfos = par.step(moves)
        assert set(aec.agents) == set(before)
        assert aec.agents[: len(par.agents)] == par.agents
        for agent in before:
            np.testing.assert_array_equal(aec.observe(agent), pobs[agent])
            assert aec.rewards[agent] == prewards[agent]
            assert aec.terminations[agent] == pterms[agent]
            assert aec.truncations[agent] == ptruncs[agent]
            assert aec.infos[agent] == pinfos[agent]
        np.testing.assert_array_equal(aec.state(), par.state())
        ended = {a for a in before if pterms[a] or ptruncs[a]}
        assert ended == set(before) - set(par.agents)
        retired: set[str] = set()
        while aec.agents and aec.agent_selection in ended - retired:
            agent = aec.agent_selection
            obs, reward, term, trunc, info = aec.last()
            np.testing.assert_array_equal(obs, pobs[agent])
            assert (reward, term, trunc, info) == (
                prewards[agent],
                pterms[agent],
                ptruncs[agent],
                pinfos[agent],
            )
            aec.step(None)
            retired.add(agent)
            assert agent not in aec.agents
        assert retired == ended
        assert aec.agents == par.agents
        if par.agents:
            assert aec.agent_selection == par.agents[0]


# The keys FlockingVecEnv puts in infos[0] for the whole batch.
BATCH_KEYS = {"reward_terms", "contacts", "alive", "final_metrics"}


@PROPERTY
@given(cases(robust=True), st.integers(1, 3))
def test_vec_env_world_0_replays_the_parallel_env_robust(case: Case, n_worlds: int) -> None:
    vec_env = pytest.importorskip("training.sb3.vec_env")
    venv = vec_env.FlockingVecEnv(n_worlds=n_worlds, seed=case.seed, **case.kwargs)
    par = flocking_v0.parallel_env(**case.kwargs)
    n = case.n
    failures_on = par.unwrapped.params.failure_rate > 0.0
    zeros = np.zeros(par.unwrapped.params.obs_dim, dtype=np.float32)
    pobs, _ = par.reset(seed=case.seed, options=case.options)
    venv.set_options(case.options)
    vobs = venv.reset()
    np.testing.assert_array_equal(vobs[:n], np.stack(list(pobs.values())))
    alive = np.ones(n_worlds * n, dtype=bool)  # the rows holding a live robot
    for actions in case.actions:
        # The other worlds get other actions; every frozen row NaN, which must be ignored.
        batch = np.concatenate([actions] + [actions[::-1] * -0.5] * (n_worlds - 1))
        batch[~alive] = np.nan
        before = list(par.agents)
        vobs, vrewards, dones, infos = venv.step(batch)
        pobs, prewards, pterms, ptruncs, pinfos = par.step(live_actions(par, actions))
        ended = not par.agents
        terms = infos[0]["reward_terms"]
        for i, agent in enumerate(par.possible_agents):
            info = {k: v for k, v in infos[i].items() if i or k not in BATCH_KEYS}
            if agent not in before:  # failed in an earlier step: frozen
                assert vrewards[i] == 0.0 and not infos[0]["contacts"][i]
                assert all(terms[name][i] == 0.0 for name in terms)
                if ended:  # the world's end: terminated on its zeros
                    assert dones[i]
                    assert info.keys() == {"TimeLimit.truncated", "terminal_observation"}
                    assert not info["TimeLimit.truncated"]
                    np.testing.assert_array_equal(info["terminal_observation"], zeros)
                else:
                    assert not dones[i] and info == {}
                    np.testing.assert_array_equal(vobs[i], zeros)
                continue
            assert vrewards[i] == np.float32(prewards[agent])
            assert infos[0]["contacts"][i] == pinfos[agent]["contact"]
            for name in terms:
                assert terms[name][i] == np.float32(pinfos[agent][name])
            if pterms[agent]:  # failed in this step: a termination on its last observation
                assert dones[i]
                assert info.keys() == {"TimeLimit.truncated", "terminal_observation", "failed"}
                assert info["failed"] is True and info["TimeLimit.truncated"] is False
                np.testing.assert_array_equal(info["terminal_observation"], pobs[agent])
                if not ended:
                    np.testing.assert_array_equal(vobs[i], zeros)
            elif ended:  # live at the world's end: truncated
                assert ptruncs[agent] and dones[i]
                assert info.keys() == {"TimeLimit.truncated", "terminal_observation"}
                assert info["TimeLimit.truncated"] is True
                np.testing.assert_array_equal(info["terminal_observation"], pobs[agent])
            else:
                assert not dones[i] and info == {}
                np.testing.assert_array_equal(vobs[i], pobs[agent])
        if ended:  # the VecEnv reset world 0 at once, continuing its generator
            pobs, _ = par.reset()
            np.testing.assert_array_equal(vobs[:n], np.stack(list(pobs.values())))
        if failures_on:
            alive = infos[0]["alive"]
            assert alive.shape == (n_worlds * n,) and alive.dtype == bool
            expected = [a in par.agents for a in par.possible_agents]
            assert alive[:n].tolist() == expected
        else:
            assert "alive" not in infos[0]
        np.testing.assert_array_equal(venv.envs[0].positions, par.unwrapped.positions)


@PROPERTY
@given(cases(max_robots=16, robust=True), st.randoms(use_true_random=False))
def test_rule_policy_permutes_with_the_robots_robust(case: Case, random: Any) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    policy = LeeChongPolicy(env)
    obs, _ = env.reset(seed=case.seed, options=case.options)
    for actions in case.actions:
        if not env.agents:
            obs, _ = env.reset()
        step_obs = obs  # the step's observations, the agents that just failed included
        obs = {a: obs[a] for a in env.agents}  # the live agents' (noisy) observations
        check_permutation(policy, obs, env.agents, random)
        if random.random() < 0.5:
            obs, *_ = env.step(live_actions(env, actions))
        else:  # the policy on the step's dict: its actions for failed agents are ignored
            obs, *_ = env.step(policy(step_obs))


# ---- the import contracts ---------------------------------------------------------------
# `lint-imports` (scripts/test.sh) checks the contracts of pyproject.toml. These tests show
# that each contract fails when an import crosses it, on a copy of the packages.

VIOLATIONS = {
    "layers": ("swarm_env/params.py", "import training.runs.config\n"),
    "light": ("baselines/lee_chong/policy.py", "import torch\n"),
    "world-layers": ("swarm_env/world.py", "from swarm_env import env\n"),
    "pure-world": ("swarm_env/sensing.py", "import gymnasium\n"),
}


def lint_imports(root: Path, *contracts: str) -> subprocess.CompletedProcess[str]:
    args = [f"--contract={c}" for c in contracts]
    code = "import sys; from importlinter.cli import lint_imports_command as c; c()"
    return subprocess.run(
        [sys.executable, "-c", code, "--no-cache", *args],
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("importlinter")
    root = tmp_path_factory.mktemp("layers")
    for package in ("swarm_env", "baselines", "training"):
        shutil.copytree(ROOT / package, root / package, ignore=shutil.ignore_patterns("*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
    return root


def test_import_contracts_hold() -> None:
    pytest.importorskip("importlinter")
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize("contract", sorted(VIOLATIONS))
def test_import_contract_fails_on_a_violation(package_copy: Path, contract: str) -> None:
    path, line = VIOLATIONS[contract]
    target = package_copy / path
    original = target.read_text(encoding="utf-8")
    target.write_text(original + line, encoding="utf-8")
    try:
        result = lint_imports(package_copy, contract)
    finally:
        target.write_text(original, encoding="utf-8")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "BROKEN" in result.stdout and "1 broken" in result.stdout, result.stdout


def test_importing_swarm_env_and_baselines_loads_no_training_stack() -> None:
    # import-linter sees the project's own imports; this sees what actually gets loaded,
    # through the dependencies too.
    heavy = ("torch", "stable_baselines3", "supersuit", "ray", "torchrl", "benchmarl")
    code = (
        "import sys\n"
        "import swarm_env\n"
        "from swarm_env import flocking_v0\n"
        "import baselines\n"
        "flocking_v0.env(n_robots=3); flocking_v0.parallel_env(n_robots=3).reset(seed=0)\n"
        f"bad = [m for m in {heavy!r} if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run(
        [sys.executable, "-c", code], check=True, env={**os.environ, "PYTHONPATH": str(ROOT)}
    )
