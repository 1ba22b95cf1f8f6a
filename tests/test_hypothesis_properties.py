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
- world 0 of ``training.vec_env.FlockingVecEnv`` replays the parallel env with the same
  seed, automatic resets included;
- the rule policy (``baselines.LeeChongPolicy``) treats robots alike: permuting the order
  of the observations permutes the actions the same way, bit for bit.

The default number of examples keeps this file short; set ``SWARM_ENV_HYPOTHESIS_EXAMPLES``
to run more (``SWARM_ENV_HYPOTHESIS_EXAMPLES=2000 python -m pytest
tests/test_hypothesis_properties.py``). The test marked slow runs the rollout invariants on
bigger swarms and longer episodes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines import LeeChongPolicy
from swarm_env import SCENARIOS, flocking_v0
from swarm_env.env import FlockingEnv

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


@st.composite
def cases(draw: st.DrawFn, max_robots: int = 12, max_cycles: int = 12) -> Case:
    """A config, a seed and up to ``max_cycles + 3`` steps of actions (past a truncation)."""
    kwargs = draw(configs(max_robots, max_cycles))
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
    vec_env = pytest.importorskip("training.vec_env")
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


@PROPERTY
@given(cases(max_robots=16), st.randoms(use_true_random=False))
def test_rule_policy_permutes_with_the_robots(case: Case, random: Any) -> None:
    env = flocking_v0.parallel_env(**case.kwargs)
    policy = LeeChongPolicy(env)
    obs, _ = env.reset(seed=case.seed, options=case.options)
    for actions in case.actions:
        if not env.agents:
            obs, _ = env.reset()
        batch = np.stack(list(obs.values()))
        perm = np.array(random.sample(range(case.n), case.n))
        acts = policy.act(batch)
        codes = policy.last_behavior.copy()
        np.testing.assert_array_equal(policy.act(batch[perm]), acts[perm])
        np.testing.assert_array_equal(policy.last_behavior, codes[perm])
        # The dict form: keys in another order, each agent still gets its own action.
        keys = [env.agents[i] for i in perm]
        shuffled = policy({k: obs[k] for k in keys})
        assert list(shuffled) == keys
        for k, i in zip(keys, perm):
            np.testing.assert_array_equal(shuffled[k], acts[i])
        # Step on the drawn actions, so that the next observations are varied.
        obs, *_ = env.step(as_dict(env, actions))


# ---- the import contracts ---------------------------------------------------------------
# `lint-imports` (scripts/test.sh) checks the contracts of pyproject.toml. These tests show
# that each contract fails when an import crosses it, on a copy of the packages.

VIOLATIONS = {
    "layers": ("swarm_env/params.py", "import training.config\n"),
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
