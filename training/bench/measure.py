"""The measurements of ``swarm-env bench``, each run in a fresh interpreter so that its peak
resident memory (RSS) is its own: ``python -m training.bench.measure SPEC_JSON`` prints the
JSON row of one configuration."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from training.bench.report import failed
from training.bench.timing import (
    cycling,
    peak_rss_mb,
    rates,
    time_ppo_learn,
    timed,
)

PACKAGE_ROOT = Path(__file__).resolve().parents[2]
"""The folder holding the ``training`` package (the repository root in a checkout): the
subprocesses, the peers' interpreter included, import ``training`` from there."""


def bench_env_step(
    n_robots: int, scenario: str, policy: str, target_s: float, repeats: int, seed: int = 0
) -> dict[str, Any]:
    """``step()`` throughput of the PettingZoo env with random actions or the rule policy."""
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=n_robots, scenario=scenario, max_cycles=10**9)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    agents = list(env.agents)
    state: dict[str, Any] = {"obs": obs}
    step: Callable[[], object]
    if policy == "random":
        bank = [dict(zip(agents, rng.uniform(-1, 1, (n_robots, 2)))) for _ in range(16)]
        step = cycling(env.step, bank)
    elif policy == "rules":
        from baselines import LeeChongPolicy

        rules = LeeChongPolicy(env)

        def step() -> None:
            state["obs"] = env.step(rules(state["obs"]))[0]

    else:
        raise ValueError(f"policy must be 'random' or 'rules', got {policy!r}")
    per, times, calls = timed(step, target_s, repeats)
    return {
        "bench": "env_step",
        "scenario": scenario,
        "policy": policy,
        "n_robots": n_robots,
        **rates(n_robots, per, times, calls),
    }


def adapt(raw: Any, action_dict: dict[str, Any], result: Any) -> Any:
    """What ``FlockingEnv.step`` does around the world's step, as ``bench_split`` times it:
    the actions' dict to an array, and the result to the five per-agent dicts (over every
    robot: ``live`` None, as ``step`` passes while no robot has failed)."""
    raw.actions_to_array(action_dict)
    return raw.outputs(result, None)


def bench_split(n_robots: int, scenario: str, target_s: float, repeats: int) -> dict[str, Any]:
    """Where a step's time goes, each part timed alone on one state with the code
    ``step()`` runs: sensing, dynamics (obstacle pushes and cuts), reward, the PettingZoo
    adapter (action validation, the five per-agent dicts), and ``metrics()`` (not in a
    step); ``step_ms`` is whole steps as the env evolves, and ``other_ms`` what the parts
    do not account for (the rest of the step's glue, and the state moving on)."""
    from swarm_env import flocking_v0, rewards

    env = flocking_v0.parallel_env(n_robots=n_robots, scenario=scenario, max_cycles=10**9)
    env.reset(seed=0)
    raw = env.unwrapped
    world = raw.world
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (n_robots, 2))
    for _ in range(20):  # leave the start square's special spacing
        env.step(dict(zip(env.agents, actions)))
    action_dict = dict(zip(env.agents, actions))
    disp = world.to_world(actions)
    result = world.step(actions)  # one more step, to have a result for the adapter

    def dynamics() -> None:
        world.to_world(actions)
        world.field.update(world.t)
        world.move(disp)

    def adapter() -> None:
        adapt(raw, action_dict, result)

    parts = {
        "sensing": world.observe,
        "dynamics": dynamics,
        "reward": lambda: rewards.total_reward(
            rewards.reward_terms(
                world.positions,
                disp,
                result.contacts,
                world.neighbors,
                world.goal_dir,
                world.params,
            )
        ),
        "adapter": adapter,
        "metrics": raw.metrics,
    }
    out: dict[str, Any] = {"bench": "split", "scenario": scenario, "n_robots": n_robots}
    for name, fn in parts.items():
        out[f"{name}_ms"] = round(1e3 * timed(fn, target_s / 2, repeats)[0], 4)
    bank = [dict(zip(env.agents, rng.uniform(-1, 1, (n_robots, 2)))) for _ in range(16)]
    total = 1e3 * timed(cycling(env.step, bank), target_s / 2, repeats)[0]
    out["step_ms"] = round(total, 4)
    parts_ms = sum(out[f"{name}_ms"] for name in ("sensing", "dynamics", "reward", "adapter"))
    out["other_ms"] = round(total - parts_ms, 4)
    return out


def bench_policy(n_robots: int, scenario: str, target_s: float, repeats: int) -> dict[str, Any]:
    """The rule policy's own cost per step: ``act`` on one (N, obs_dim) batch."""
    from baselines import LeeChongPolicy
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=n_robots, scenario=scenario, max_cycles=10**9)
    obs, _ = env.reset(seed=0)
    policy = LeeChongPolicy(env)
    for _ in range(50):
        obs = env.step(policy(obs))[0]
    batch = np.stack(list(obs.values()))
    per, times, _ = timed(lambda: policy.act(batch), target_s, repeats)
    return {
        "bench": "policy",
        "scenario": scenario,
        "n_robots": n_robots,
        "ms_per_act": round(1e3 * per, 4),
        "repeat_s": [round(t, 4) for t in times],
    }


def bench_vecenv(
    n_worlds: int, n_robots: int, target_s: float, repeats: int, route: str = "native"
) -> dict[str, Any]:
    """Collection throughput of an SB3 VecEnv over ``n_worlds`` fig7 worlds, random actions:
    ours (``route="native"``, ``FlockingVecEnv``) or the PettingZoo tutorial route through
    SuperSuit (``route="supersuit"``, ``training.sb3.supersuit_route``, with its fixes)."""
    if route == "native":
        from training.sb3.vec_env import FlockingVecEnv

        venv: Any = FlockingVecEnv(
            n_worlds=n_worlds, seed=0, n_robots=n_robots, scenario="fig7", max_cycles=200
        )
    elif route == "supersuit":
        from training.sb3.supersuit_route import make_supersuit_vec_env

        venv = make_supersuit_vec_env(n_worlds, n_robots=n_robots, scenario="fig7", max_cycles=200)
        venv.seed(0)
    else:
        raise ValueError(f"route must be 'native' or 'supersuit', got {route!r}")
    venv.reset()
    rng = np.random.default_rng(0)
    bank = [rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32) for _ in range(16)]

    def step(actions: np.ndarray) -> None:
        venv.step_async(actions)
        venv.step_wait()

    per, times, calls = timed(cycling(step, bank), target_s, repeats)
    return {
        "bench": "vecenv",
        "route": route,
        "scenario": "fig7",
        "n_worlds": n_worlds,
        "n_robots": n_robots,
        "num_envs": venv.num_envs,
        **rates(venv.num_envs, per, times, calls),
    }


def bench_ppo(
    n_robots: int, total_timesteps: int, repeats: int, n_steps: int = 2048, batch_size: int = 64
) -> dict[str, Any]:
    """PPO ``learn()`` timesteps/s (SB3's count: one per robot per step), SB3 defaults but
    for ``n_steps`` and ``batch_size``, one world of ``n_robots`` (= that many SB3 sub-envs),
    as the SuperSuit peer figure."""
    import torch

    from training.sb3.vec_env import FlockingVecEnv

    torch.set_num_threads(1)

    def make() -> Any:
        return FlockingVecEnv(n_worlds=1, seed=0, n_robots=n_robots, scenario="fig7", max_cycles=25)

    return {
        "bench": "ppo",
        "scenario": "fig7",
        "n_robots": n_robots,
        "max_cycles": 25,
        **time_ppo_learn(make, n_robots, total_timesteps, repeats, 0, n_steps, batch_size),
        "torch_threads": 1,
    }


ADAPTERS = ("vecenv", "torchrl", "pettingzoo", "rllib")
"""The adapters ``--only adapters`` times side by side, in robot-steps/s (random actions,
fig7): the raw SB3 ``FlockingVecEnv``, the batched ``training.torchrl.env.FlockingTorchRLEnv``,
PettingZoo's per-agent dict path (one world: ``step()`` of ``flocking_v0.parallel_env``)
and RLlib's env runners (``training.rllib.sampling_rate``)."""


def bench_adapter(
    adapter: str,
    n_worlds: int,
    n_robots: int,
    target_s: float,
    repeats: int,
    num_env_runners: int = 0,
) -> dict[str, Any]:
    """One adapter's collection throughput at ``n_worlds`` × ``n_robots`` (``ADAPTERS``).

    The VecEnv and TorchRL env step every world at once and reset a world when it ends (after
    200 steps), so both time the same work; PettingZoo's dict path steps one world of
    ``n_robots`` (``n_worlds`` is recorded as 1). RLlib's figure is its env runners' sampling
    rate over ``num_env_runners`` runners, each stepping one world through RLlib's
    ``ParallelPettingZooEnv`` (its own method: ``training.rllib.sampling_rate``)."""
    row: dict[str, Any] = {"bench": "adapter", "adapter": adapter, "scenario": "fig7"}
    if adapter == "vecenv":
        got = bench_vecenv(n_worlds, n_robots, target_s, repeats, route="native")
        return got | row
    if adapter == "pettingzoo":
        got = bench_env_step(n_robots, "fig7", "random", target_s, repeats)
        return got | row | {"n_worlds": 1}
    if adapter == "torchrl":
        import torch

        from training.torchrl.env import FlockingTorchRLEnv

        torch.set_num_threads(1)
        env = FlockingTorchRLEnv(
            n_worlds=n_worlds, n_robots=n_robots, scenario="fig7", max_cycles=200
        )
        env.set_seed(0)
        state = {"td": env.reset()}
        gen = torch.Generator().manual_seed(0)
        shape = (n_worlds, n_robots, 2)
        bank = [torch.rand(shape, generator=gen) * 2 - 1 for _ in range(16)]

        def step(actions: Any) -> None:
            td = state["td"]
            td.set(env.action_key, actions)
            state["td"] = env.step_and_maybe_reset(td)[1]

        per, times, calls = timed(cycling(step, bank), target_s, repeats)
        return row | {
            "n_worlds": n_worlds,
            "n_robots": n_robots,
            **rates(n_worlds * n_robots, per, times, calls),
        }
    if adapter == "rllib":
        from training.rllib import sampling_rate

        got = sampling_rate(n_robots, num_env_runners, scenario="fig7", iterations=repeats)
        return {**got, **row, "n_worlds": num_env_runners, "peak_rss_mb": peak_rss_mb()}
    raise ValueError(f"adapter must be one of {ADAPTERS}, got {adapter!r}")


WORKERS: dict[str, Callable[..., dict[str, Any]]] = {
    "env_step": bench_env_step,
    "split": bench_split,
    "policy": bench_policy,
    "vecenv": bench_vecenv,
    "ppo": bench_ppo,
    "adapter": bench_adapter,
}


def worker(spec: dict[str, Any]) -> dict[str, Any]:
    """One measurement in this process (so its peak RSS is its own)."""
    kind = spec.pop("kind")
    return WORKERS[kind](**spec)


def subprocess_env() -> dict[str, str]:
    """This process's environment with ``PACKAGE_ROOT`` first on ``PYTHONPATH``, so another
    interpreter (the peers' venv) imports this checkout's ``training``."""
    env = dict(os.environ)
    rest = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = str(PACKAGE_ROOT) + (os.pathsep + rest if rest else "")
    return env


def in_subprocess(spec: dict[str, Any], python: str | None = None) -> dict[str, Any]:
    """Run ``worker(spec)`` (or a peer module) in a fresh interpreter; its JSON result, or
    a row with ``"error"`` (the end of its stderr) if it failed."""
    if spec.get("kind") == "peer":
        cmd = [python or sys.executable, "-m", "training.bench.peers", "--peer", spec["peer"]]
        cmd += ["--n", str(spec["n"]), "--repeats", str(spec["repeats"])]
        if "timesteps" in spec:
            cmd += ["--timesteps", str(spec["timesteps"])]
            cmd += ["--n-steps", str(spec["n_steps"]), "--batch-size", str(spec["batch_size"])]
        else:
            cmd += ["--target-s", str(spec["target_s"])]
    else:
        cmd = [sys.executable, "-m", "training.bench.measure", json.dumps(spec)]
    done = subprocess.run(
        cmd, capture_output=True, text=True, check=False, cwd=PACKAGE_ROOT, env=subprocess_env()
    )
    lines = done.stdout.strip().splitlines()
    if done.returncode != 0 or not lines:
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        return {
            "bench": spec.get("kind"),
            "error": tail or f"exit status {done.returncode}",
            "spec": spec,
        }
    try:
        row: dict[str, Any] = json.loads(lines[-1])
    except json.JSONDecodeError:
        return {
            "bench": spec.get("kind"),
            "error": f"not a JSON result: {lines[-1]!r}",
            "spec": spec,
        }
    if failed(row):
        row.setdefault("spec", spec)
    return row


if __name__ == "__main__":
    print(json.dumps(worker(json.loads(sys.argv[1]))), flush=True)
