"""``swarm-env bench``: how fast the env steps, measured as medians of timed repeats.

Each configuration gets a warm-up, then ``--repeats`` timed repeats of about ``--target-s``
seconds; the table reports the median. The machine is shared and noisy: compare ratios
measured in one run, never figures from different runs. Each robot count runs in a fresh
subprocess so its peak resident memory (RSS) is its own.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.render import save_figure


def timed(
    step: Callable[[], object], target_s: float, repeats: int, warm_s: float = 0.3
) -> tuple[float, list[float], int]:
    """Median seconds per call of ``step``, the raw repeat times, and calls per repeat."""
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < warm_s:
        step()
        n += 1
    per = (time.perf_counter() - t0) / n
    calls = max(3, min(200_000, int(target_s / per)))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / calls, times, calls


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cycling(step: Callable[[Any], object], bank: Sequence[Any]) -> Callable[[], object]:
    """A no-argument step feeding ``bank``'s pre-drawn joint actions to ``step`` in turn, so
    the timed loop holds only the step itself."""
    actions = itertools.cycle(bank)
    return lambda: step(next(actions))


def rates(n_robots: int, per: float, times: Sequence[float], calls: int) -> dict[str, Any]:
    """The common fields of a throughput measurement: median seconds ``per`` step."""
    return {
        "steps_per_repeat": calls,
        "repeat_s": [round(t, 4) for t in times],
        "ms_per_step": round(1e3 * per, 4),
        "env_steps_per_s": round(1.0 / per, 3),
        "robot_steps_per_s": round(n_robots / per, 1),
        "peak_rss_mb": round(peak_rss_mb(), 1),
    }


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
        raw.actions_to_array(action_dict)
        raw._outputs(result, False)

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
    SuperSuit (``route="supersuit"``, ``training.supersuit_route``, with its fixes)."""
    if route == "native":
        from training.vec_env import FlockingVecEnv

        venv: Any = FlockingVecEnv(
            n_worlds=n_worlds, seed=0, n_robots=n_robots, scenario="fig7", max_cycles=200
        )
    elif route == "supersuit":
        from training.supersuit_route import make_supersuit_vec_env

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


def rollout_timer() -> Any:
    """An SB3 callback adding up the time spent collecting rollouts (env + policy forward)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class RolloutTimer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.seconds = 0.0
            self._t0 = 0.0

        def _on_rollout_start(self) -> None:
            self._t0 = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.seconds += time.perf_counter() - self._t0

        def _on_step(self) -> bool:
            return True

    return RolloutTimer()


def time_step_wait(venv: Any) -> list[float]:
    """Make ``venv.step_wait`` add its time to the returned one-item list (SB3's
    ``VecEnv.step`` calls ``self.step_wait()``, so the instance attribute is what runs)."""
    total = [0.0]
    step_wait = venv.step_wait

    def timed() -> Any:
        t0 = time.perf_counter()
        out = step_wait()
        total[0] += time.perf_counter() - t0
        return out

    venv.step_wait = timed
    return total


def time_ppo_learn(
    make_env: Callable[[], Any],
    n_envs: int,
    total_timesteps: int,
    repeats: int,
    seed: int,
    n_steps: int = 2048,
    batch_size: int = 64,
) -> dict[str, Any]:
    """Wall and rollout times of ``repeats`` fresh PPO ``learn()`` runs (after a short
    warm-up run), as the result fields of a PPO measurement; SB3's defaults but for
    ``n_steps`` and ``batch_size`` (SB3's own defaults: 2048 and 64). ``env_s`` is the part
    of the rollout spent in the VecEnv's ``step_wait`` (auto-resets included), the rest of
    the rollout being SB3's own per-step work."""
    from stable_baselines3 import PPO

    PPO("MlpPolicy", make_env(), n_steps=64, seed=seed, device="cpu").learn(64 * n_envs * 2)
    walls, rollouts, envs, counts = [], [], [], []
    for _ in range(repeats):
        venv = make_env()
        env_s = time_step_wait(venv)
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=n_steps,
            batch_size=batch_size,
            seed=seed,
            device="cpu",
            verbose=0,
        )
        timer = rollout_timer()
        t0 = time.perf_counter()
        model.learn(total_timesteps=total_timesteps, callback=timer)
        walls.append(time.perf_counter() - t0)
        rollouts.append(timer.seconds)
        envs.append(env_s[0])
        counts.append(model.num_timesteps)
    return {
        "n_steps": n_steps,
        "batch_size": batch_size,
        "env_s": [round(x, 3) for x in envs],
        "sb3_timesteps": counts[0],
        "wall_s": [round(x, 3) for x in walls],
        "timesteps_per_s": round(counts[0] / statistics.median(walls), 1),
        "rollout_s": [round(x, 3) for x in rollouts],
        "rollout_timesteps_per_s": round(counts[0] / statistics.median(rollouts), 1),
    }


def bench_ppo(
    n_robots: int, total_timesteps: int, repeats: int, n_steps: int = 2048, batch_size: int = 64
) -> dict[str, Any]:
    """PPO ``learn()`` timesteps/s (SB3's count: one per robot per step), SB3 defaults but
    for ``n_steps`` and ``batch_size``, one world of ``n_robots`` (= that many SB3 sub-envs),
    as the SuperSuit peer figure."""
    import torch

    from training.vec_env import FlockingVecEnv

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


WORKERS: dict[str, Callable[..., dict[str, Any]]] = {
    "env_step": bench_env_step,
    "split": bench_split,
    "policy": bench_policy,
    "vecenv": bench_vecenv,
    "ppo": bench_ppo,
}


def worker(spec: dict[str, Any]) -> dict[str, Any]:
    """One measurement in this process (so its peak RSS is its own)."""
    kind = spec.pop("kind")
    return WORKERS[kind](**spec)


def in_subprocess(spec: dict[str, Any], python: str | None = None) -> dict[str, Any]:
    """Run ``worker(spec)`` (or a peer module) in a fresh interpreter; its JSON result."""
    if spec.get("kind") == "peer":
        cmd = [python or sys.executable, "-m", "training.peers", "--peer", spec["peer"]]
        cmd += ["--n", str(spec["n"]), "--repeats", str(spec["repeats"])]
        if "timesteps" in spec:
            cmd += ["--timesteps", str(spec["timesteps"])]
            cmd += ["--n-steps", str(spec["n_steps"]), "--batch-size", str(spec["batch_size"])]
        else:
            cmd += ["--target-s", str(spec["target_s"])]
    else:
        cmd = [sys.executable, "-m", "training.bench", "--worker", json.dumps(spec)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        return {"bench": spec.get("kind"), "error": tail, "spec": spec}
    return json.loads(done.stdout.strip().splitlines()[-1])


PARTS = ("step", "split", "policy", "vecenv", "ppo", "peers")


def merge_ppo_repeats(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per PPO measurement ("ppo" ours, "peer_ppo" the peer's) out of the one-repeat
    rows ``main`` runs in turn: their wall and rollout times pooled, rates from the medians,
    and ``pair_ratios``, the peer's wall time over ours for each pair run back to back."""
    out = [r for r in rows if r.get("bench") not in ("ppo", "peer_ppo") or "error" in r]
    merged: dict[str, dict[str, Any]] = {}
    for kind in ("ppo", "peer_ppo"):
        runs = [r for r in rows if r.get("bench") == kind and "error" not in r]
        if not runs:
            continue
        walls = [w for r in runs for w in r["wall_s"]]
        rollouts = [x for r in runs for x in r["rollout_s"]]
        envs = [x for r in runs for x in r.get("env_s", [])]
        ts = runs[0]["sb3_timesteps"]
        if any(r["sb3_timesteps"] != ts for r in runs):
            raise ValueError(f"{kind} runs disagree on their timestep count")
        merged[kind] = {
            **runs[0],
            "wall_s": walls,
            "rollout_s": rollouts,
            "env_s": envs,
            "timesteps_per_s": round(ts / statistics.median(walls), 1),
            "rollout_timesteps_per_s": round(ts / statistics.median(rollouts), 1),
            "merged_from": len(runs),
        }
    if "ppo" in merged and "peer_ppo" in merged:
        ours, peer = merged["ppo"], merged["peer_ppo"]
        same = ("sb3_timesteps", "n_steps", "batch_size")
        if all(ours.get(k) == peer.get(k) for k in same):
            ours["pair_ratios"] = [
                round(p / o, 3) for o, p in zip(ours["wall_s"], peer["wall_s"], strict=False)
            ]
    return out + list(merged.values())


# ---- report ---------------------------------------------------------------------------------
def ppo_setting(row: dict[str, Any]) -> str:
    """The PPO hyper-parameters of a row, as the table heading states them."""
    n_steps, batch = row.get("n_steps", 2048), row.get("batch_size", 64)
    if (n_steps, batch) == (2048, 64):
        return "SB3 defaults: n_steps 2048 per sub-env, batch 64, 10 epochs"
    return f"SB3 defaults but n_steps {n_steps} per sub-env and batch {batch}; 10 epochs"


def fmt_rate(x: float) -> str:
    return f"{x:,.0f}" if x >= 100 else f"{x:,.2f}"


def md_section(
    title: str, header: Sequence[str], lines: Sequence[str], note: str | None = None
) -> list[str]:
    """A "### title" heading, an optional note, and a table of ``lines`` under ``header``."""
    out = [f"### {title}", ""]
    if note:
        out += [note, ""]
    return [*out, "| " + " | ".join(header) + " |", "|" + "---|" * len(header), *lines, ""]


def markdown_report(rows: list[dict[str, Any]], meta: dict[str, Any], command: str) -> str:
    """The tables, as printed to the terminal and pasted into docs/performance.md."""
    out = [
        f"Command: `{command}`  ",
        f"Machine: {meta['machine']}, {meta['cores']} cores, "
        f"Python {meta['python']}, numpy {meta['numpy']}; medians of {meta['repeats']} "
        f"repeats of ~{meta['target_s']} s after a warm-up.",
        "",
    ]
    errors = [r for r in rows if "error" in r or "skipped" in r]
    rows = [r for r in rows if r not in errors]  # failed measurements are listed at the end
    med = statistics.median
    steps = [r for r in rows if r.get("bench") == "env_step"]
    if steps:
        out += md_section(
            "`step()` throughput (PettingZoo API, one env)",
            [
                "scenario",
                "actions",
                "N",
                "ms/step",
                "env-steps/s",
                "robot-steps/s",
                "µs per robot-step",
                "peak RSS (MB)",
            ],
            [
                f"| {r['scenario']} | {r['policy']} | {r['n_robots']:,} | {r['ms_per_step']:.3f} "
                f"| {fmt_rate(r['env_steps_per_s'])} | {fmt_rate(r['robot_steps_per_s'])} | "
                f"{1e3 * r['ms_per_step'] / r['n_robots']:.2f} | {r['peak_rss_mb']:.0f} |"
                for r in steps
            ],
        )
    splits = [r for r in rows if r.get("bench") == "split"]
    if splits:
        out += md_section(
            "Where a step's time goes (ms; random actions)",
            [
                "scenario",
                "N",
                "sensing",
                "dynamics",
                "reward",
                "PettingZoo adapter: checks, dicts, infos",
                "other",
                "step total",
                "metrics() (not in step)",
            ],
            [
                f"| {r['scenario']} | {r['n_robots']:,} | {r['sensing_ms']:.3f} | "
                f"{r['dynamics_ms']:.3f} | {r['reward_ms']:.3f} | {r['adapter_ms']:.3f} | "
                f"{r['other_ms']:.3f} | {r['step_ms']:.3f} | {r['metrics_ms']:.3f} |"
                for r in splits
            ],
            note="Each part timed alone on one state; `step()` timed as the env evolves; 'other'"
            " is the step minus the parts (glue, and the state moving on; can be negative).",
        )
    pol = [r for r in rows if r.get("bench") == "policy"]
    if pol:
        out += md_section(
            "The rule policy's own cost (`LeeChongPolicy.act` on one batch)",
            ["scenario", "N", "ms per act"],
            [f"| {r['scenario']} | {r['n_robots']:,} | {r['ms_per_act']:.3f} |" for r in pol],
        )
    vec = [r for r in rows if r.get("bench") == "vecenv"]
    if vec:
        route_name = {"native": "FlockingVecEnv", "supersuit": "SuperSuit (tutorial route)"}
        out += md_section(
            "SB3 VecEnv collection (random actions, fig7)",
            ["route", "worlds", "robots each", "SB3 envs", "ms/step", "robot-steps/s"],
            [
                f"| {route_name[r.get('route', 'native')]} | {r['n_worlds']} | {r['n_robots']} | "
                f"{r['num_envs']} | {r['ms_per_step']:.3f} | {fmt_rate(r['robot_steps_per_s'])} |"
                for r in vec
            ],
        )
    ppo = [r for r in rows if r.get("bench") in ("ppo", "peer_ppo")]
    if ppo:
        lines = []
        for r in ppo:
            name = "swarm_env FlockingVecEnv" if r["bench"] == "ppo" else r.get("what", "peer")
            env_s = f"{med(r['env_s']):.2f}" if r.get("env_s") else "–"
            grad = med(w - x for w, x in zip(r["wall_s"], r["rollout_s"], strict=True))
            lines.append(
                f"| {name} | {r['n_robots']} | {r['sb3_timesteps']:,} | {med(r['wall_s']):.2f} "
                f"| {med(r['rollout_s']):.2f} | {env_s} | {grad:.2f} | "
                f"{fmt_rate(r['timesteps_per_s'])} | {fmt_rate(r['rollout_timesteps_per_s'])} |"
            )
        out += md_section(
            f"PPO `learn()` ({ppo_setting(ppo[0])}; 1 torch thread)",
            [
                "what",
                "N",
                "timesteps",
                "wall (s)",
                "rollout (s)",
                "env in rollout (s)",
                "rest: gradient phase (s)",
                "timesteps/s",
                "rollout only: timesteps/s",
            ],
            lines,
            note="Medians over the runs; the rollout is split into the VecEnv's `step_wait` and"
            " SB3's own per-step work, and the rest of `learn()` is the gradient phase.",
        )
    peers = [r for r in rows if r.get("bench") == "peer" and "env_steps_per_s" in r]
    if peers:
        out += md_section(
            "Peers, same run (random actions, one env)",
            ["peer", "N", "ms/step", "env-steps/s", "robot-steps/s"],
            [
                f"| {r['peer']} {r.get('version', '')} | {r['n_robots']} | {r['ms_per_step']:.2f} "
                f"| {fmt_rate(r['env_steps_per_s'])} | {fmt_rate(r['robot_steps_per_s'])} |"
                for r in peers
            ],
        )
    out += ratio_lines(rows)
    for r in errors:
        out.append(f"- not measured: {r.get('spec', r)}: {r.get('error', r.get('skipped'))}")
    return "\n".join(out) + "\n"


def ratio_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The speed goals as ratios of figures measured in this one run."""

    def find(**kw: Any) -> dict[str, Any] | None:
        for r in rows:
            if all(r.get(k) == v for k, v in kw.items()) and "error" not in r:
                return r
        return None

    lines: list[str] = []
    ours = find(bench="env_step", scenario="fig7", policy="rules", n_robots=100)
    for peer in ("vmas_flocking", "mpe2_simple_spread"):
        other = find(bench="peer", peer=peer, n_robots=100)
        if ours and other and "env_steps_per_s" in other:
            ratio = ours["env_steps_per_s"] / other["env_steps_per_s"]
            lines.append(
                f"- fig7, 100 robots, rule policy in the loop vs {peer} at 100 agents: "
                f"**{ratio:,.0f}×** env-steps/s"
            )
    a = find(bench="ppo")
    b = find(bench="peer_ppo")
    if a and b and any(a.get(k) != b.get(k) for k in ("n_steps", "batch_size")):
        lines.append("- PPO learn(): not compared, the two ran with different hyper-parameters")
    elif a and b:
        pairs = a.get("pair_ratios")
        each = (
            f"; each pair run back to back: {', '.join(f'{x:.2f}' for x in pairs)}" if pairs else ""
        )
        lines.append(
            f"- PPO learn(): **{a['timesteps_per_s'] / b['timesteps_per_s']:.2f}×** "
            "SuperSuit + MPE2 at the same robot count and hyper-parameters (medians"
            f"{each}; rollout collection alone: "
            f"{a['rollout_timesteps_per_s'] / b['rollout_timesteps_per_s']:.2f}×)"
        )
    for w in sorted(
        {r["n_worlds"] for r in rows if r.get("bench") == "vecenv" and "error" not in r}
    ):
        native = find(bench="vecenv", route="native", n_worlds=w)
        tutorial = find(bench="vecenv", route="supersuit", n_worlds=w)
        if native and tutorial:
            lines.append(
                f"- VecEnv collection, {w} × {native['n_robots']} robots: FlockingVecEnv "
                f"**{native['robot_steps_per_s'] / tutorial['robot_steps_per_s']:.2f}×** the "
                "SuperSuit route over the same env"
            )
    return ["### Ratios (this run)", "", *lines, ""] if lines else []


def plot_scaling(rows: list[dict[str, Any]], path: Path) -> Path:
    """Cost per robot-step against N (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    steps = [r for r in rows if r.get("bench") == "env_step" and "error" not in r]
    for scen in sorted({r["scenario"] for r in steps}):
        for pol in sorted({r["policy"] for r in steps}):
            sel = sorted(
                (r for r in steps if r["scenario"] == scen and r["policy"] == pol),
                key=lambda r: r["n_robots"],
            )
            if sel:
                ns = [r["n_robots"] for r in sel]
                us = [1e3 * r["ms_per_step"] / r["n_robots"] for r in sel]
                ax.plot(ns, us, marker="o", label=f"{scen}, {pol}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("robots N")
    ax.set_ylabel("µs per robot-step")
    ax.set_title("swarm_env: cost per robot-step vs N")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarm-env bench", description=__doc__)
    p.add_argument("--n", type=int, nargs="+", default=[10, 100, 1000, 10000])
    p.add_argument("--scenarios", nargs="+", default=["open", "fig7"])
    p.add_argument(
        "--policies", nargs="+", default=["random", "rules"], choices=["random", "rules"]
    )
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--target-s", type=float, default=1.0)
    p.add_argument(
        "--worlds",
        type=int,
        nargs="*",
        default=[1, 4, 16],
        help="VecEnv world counts (20 robots each); none to skip",
    )
    p.add_argument(
        "--routes",
        nargs="+",
        default=["native", "supersuit"],
        choices=["native", "supersuit"],
        help="VecEnv routes to time: ours, and the PettingZoo tutorial route via SuperSuit",
    )
    p.add_argument("--ppo-timesteps", type=int, default=20000, help="0 skips PPO")
    p.add_argument(
        "--ppo-n-steps", type=int, default=2048, help="PPO n_steps per sub-env (SB3's default)"
    )
    p.add_argument("--ppo-batch-size", type=int, default=64, help="PPO batch (SB3's default)")
    p.add_argument("--peers", action="store_true", help="time VMAS and MPE2 in this run too")
    p.add_argument(
        "--peers-python",
        default=None,
        help="interpreter with vmas and mpe2 installed (default: this one)",
    )
    p.add_argument("--peer-n", type=int, nargs="+", default=[10, 100])
    p.add_argument(
        "--only",
        nargs="+",
        default=list(PARTS),
        choices=list(PARTS),
        help="measure only these parts (default: all; 'peers' also needs --peers)",
    )
    p.add_argument("--out", type=Path, default=Path("bench"), help="folder for JSON/md/plot")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))), flush=True)
        return 0
    from tqdm import tqdm

    t, r = args.target_s, args.repeats
    parts = set(args.only)
    specs: list[dict[str, Any]] = []
    for scen in args.scenarios:
        if "step" in parts:
            specs += [
                dict(kind="env_step", n_robots=n, scenario=scen, policy=pol, target_s=t, repeats=r)
                for pol in args.policies
                for n in args.n
            ]
        if "split" in parts:
            specs += [
                dict(kind="split", n_robots=n, scenario=scen, target_s=t, repeats=r) for n in args.n
            ]
        if "policy" in parts:
            specs += [
                dict(kind="policy", n_robots=n, scenario=scen, target_s=t, repeats=r)
                for n in args.n
            ]
    if "vecenv" in parts:
        specs += [
            dict(kind="vecenv", n_worlds=w, n_robots=20, target_s=t, repeats=r, route=route)
            for route in args.routes
            for w in args.worlds
        ]
    if "peers" in parts and args.peers:
        for peer in ("vmas_flocking", "mpe2_simple_spread"):
            specs += [
                dict(kind="peer", peer=peer, n=n, target_s=max(t, 1.5), repeats=r)
                for n in args.peer_n
            ]
    if "ppo" in parts and args.ppo_timesteps:
        # One learn() per subprocess, ours and the peer's in turn, so a slow spell of the
        # machine hits both alike; merge_ppo_repeats gathers them afterwards.
        hyper = dict(n_steps=args.ppo_n_steps, batch_size=args.ppo_batch_size)
        ppo_ours = dict(
            kind="ppo", n_robots=10, total_timesteps=args.ppo_timesteps, repeats=1, **hyper
        )
        ppo_peer = dict(
            kind="peer",
            peer="sb3_supersuit_mpe2",
            n=10,
            timesteps=args.ppo_timesteps,
            repeats=1,
            **hyper,
        )
        for _ in range(r):
            specs.append(ppo_ours)
            if args.peers:
                specs.append(ppo_peer)
    meta = {
        "bench": "meta",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "repeats": r,
        "target_s": t,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    with open(args.out / "bench.jsonl", "w") as f:
        f.write(json.dumps(meta) + "\n")
        for spec in tqdm(specs, desc="bench", unit="config"):
            row = in_subprocess(dict(spec), args.peers_python)
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
    rows = merge_ppo_repeats(rows)
    with open(args.out / "bench.jsonl", "a") as f:
        for row in rows:
            if row.get("merged_from"):
                f.write(json.dumps(row) + "\n")
    command = "swarm-env bench " + " ".join(argv if argv is not None else sys.argv[2:])
    report = markdown_report(rows, meta, command.strip())
    (args.out / "bench.md").write_text(report)
    written = ["bench.jsonl", "bench.md"]
    if any(r.get("bench") == "env_step" and "error" not in r for r in rows):
        plot_scaling(rows, args.out / "scaling.png")
        written.append("scaling.png")
    print(report)
    print(f"wrote {args.out}/: {', '.join(written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
