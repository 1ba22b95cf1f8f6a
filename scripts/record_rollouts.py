"""Fingerprints of fixed rollouts, to show that a refactoring changed no result.

Runs the rule policy and seeded random actions on every named scenario at several swarm
sizes, and the SB3 VecEnv, and prints one line per case: the SHA-256 of every action,
observation, reward, reward term and metric the case produced, in order. Run it on the code
before and after a change and compare the outputs (``diff``): equal lines mean equal bits.

    python scripts/record_rollouts.py > before.txt      # on the old code
    python scripts/record_rollouts.py > after.txt       # on the new code
    diff before.txt after.txt && echo identical

``--without-metric NAME`` (repeatable) leaves the key NAME out of every hashed
``env.metrics()`` dict, so that a change confined to one metric can be shown to change
nothing else: run both sides with ``--without-metric min_obstacle_clearance``, say, and
every line must still be equal. An unknown NAME is refused (exit 2) before any case runs.

Only the public API is used (``flocking_v0.parallel_env``, ``baselines.LeeChongPolicy``,
``training.sb3.vec_env.FlockingVecEnv``, ``env.unwrapped.metrics()``), so the script runs
unchanged on both sides of a restructuring. Takes about a minute.
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
from collections.abc import Collection
from typing import Any

import numpy as np


def _feed(h: Any, value: Any) -> None:
    """Hash a value's exact bits (arrays by dtype, shape and bytes; the rest as JSON)."""
    if isinstance(value, np.ndarray):
        h.update(f"{value.dtype}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        for k in sorted(value):
            h.update(str(k).encode())
            _feed(h, value[k])
    elif isinstance(value, (list, tuple)):
        h.update(b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    elif isinstance(value, (float, np.floating)):
        h.update(np.float64(value).tobytes())
    else:
        h.update(json.dumps(value, default=str).encode())


def metric_names() -> list[str]:
    """The keys of ``env.metrics()``, read from a small environment."""
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=3, max_cycles=1)
    env.reset(seed=0)
    return sorted(env.unwrapped.metrics())


def parallel_case(
    scenario: str,
    n: int,
    policy: str,
    steps: int,
    seed: int,
    *,
    without: Collection[str] = (),
    **kw: Any,
) -> str:
    """Fingerprint of one parallel-env rollout; the metrics named in ``without`` are left
    out of the hashed ``env.metrics()``."""
    from baselines import LeeChongPolicy
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=n, scenario=scenario, max_cycles=steps, **kw)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1000)
    rules = LeeChongPolicy(env) if policy == "rules" else None

    def metrics() -> dict[str, Any]:
        return {k: v for k, v in env.unwrapped.metrics().items() if k not in without}

    _feed(h, np.stack([obs[a] for a in env.possible_agents]))
    while env.agents:
        if rules is not None:
            actions = rules(obs)
        else:
            draw = rng.uniform(-1.5, 1.5, (n, 2)).astype(np.float32)
            actions = dict(zip(env.agents, draw))
        _feed(h, np.stack([np.asarray(actions[a]) for a in env.possible_agents]))
        obs, rewards, terms, truncs, infos = env.step(actions)
        if obs:
            _feed(h, np.stack([obs[a] for a in env.possible_agents]))
        _feed(h, [rewards[a] for a in sorted(rewards)])
        _feed(h, [infos[a] for a in sorted(infos)])
        _feed(h, [terms[a] for a in sorted(terms)] + [truncs[a] for a in sorted(truncs)])
        if env.unwrapped.t % 25 == 0:
            _feed(h, metrics())
            _feed(h, env.unwrapped.state())
    _feed(h, metrics())
    return h.hexdigest()


def vec_case(n_worlds: int, n: int, steps: int, seed: int) -> str:
    from training.sb3.vec_env import FlockingVecEnv

    venv = FlockingVecEnv(n_worlds=n_worlds, seed=seed, n_robots=n, max_cycles=40)
    h = hashlib.sha256()
    _feed(h, venv.reset())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))
        _feed(h, [obs, rewards, dones])
        _feed(h, {k: v for k, v in infos[0].items()})
        for i in np.flatnonzero(dones):
            _feed(h, infos[i]["terminal_observation"])
    return h.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer, shorter cases")
    parser.add_argument(
        "--without-metric",
        action="append",
        default=[],
        metavar="NAME",
        help="leave the metric NAME out of the hashed env.metrics() (repeatable)",
    )
    args = parser.parse_args()
    known = metric_names()
    for name in args.without_metric:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; known: {', '.join(known)}"
            parser.error(f"--without-metric: unknown metric {name!r}{hint}")
    without = frozenset(args.without_metric)
    steps = 60 if args.quick else 200
    cases: list[tuple[str, Any]] = []
    for scenario in ("open", "fig7", "fig9", "corridor"):
        for n in (10, 100) if args.quick else (10, 40, 100, 300):
            for policy in ("rules", "random"):
                name = f"{scenario} n={n} {policy}"
                cases.append((name, (scenario, n, policy, steps, 7)))
    extra = [
        ("fig9 n=50 rules async", ("fig9", 50, "rules", steps, 3), {"activation": "asynchronous"}),
        ("fig7 n=50 rules frame=random", ("fig7", 50, "rules", steps, 4), {"frame": "random"}),
    ]
    for name, spec in cases:
        print(f"{name:<32} {parallel_case(*spec, without=without)}", flush=True)
    for name, spec, kw in extra:
        print(f"{name:<32} {parallel_case(*spec, without=without, **kw)}", flush=True)
    print(f"{'vecenv 4x20':<32} {vec_case(4, 20, 100, 11)}", flush=True)


if __name__ == "__main__":
    main()
