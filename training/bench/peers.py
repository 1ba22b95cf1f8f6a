"""Timing of the peer simulators, VMAS flocking and MPE2 simple_spread, for ``bench --peers``.

Run as ``python -m training.bench.peers --peer vmas_flocking --n 100`` with an interpreter that
has ``vmas`` (and torch) and ``mpe2`` installed; it prints one JSON line per measurement.
``swarm-env bench --peers`` runs it with ``PYTHONPATH`` set to the folder holding
``training``, so the peers' interpreter needs no install of this project; that is why this
module imports only ``training.bench.timing`` (standard library) and the peers themselves, not
``swarm_env``. The method is bench's own: a warm-up, then repeats of about ``--target-s``
seconds each, the median; random joint actions sampled before timing into a bank of 16, so
the timed loop holds only ``step()``. VMAS runs one env on the CPU with its
default flocking scenario (5 obstacles, 12 lidar rays); MPE2 runs continuous actions with
``max_cycles`` large enough that no episode ends while timing.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import version
from typing import Any

from training.bench.timing import cycling, rates, time_ppo_learn, timed


def bench_vmas_flocking(n: int, target_s: float, repeats: int, seed: int = 0) -> dict[str, Any]:
    """One row timing ``step()`` of VMAS's flocking scenario with ``n`` agents (one env on the
    CPU, random joint actions): the median of ``repeats`` repeats of about ``target_s`` s."""
    import torch
    import vmas

    torch.manual_seed(seed)
    env = vmas.make_env(
        scenario="flocking",
        num_envs=1,
        device="cpu",
        continuous_actions=True,
        max_steps=None,
        seed=seed,
        n_agents=n,
    )
    env.reset()
    bank = [[env.get_random_action(a) for a in env.agents] for _ in range(16)]
    per, times, calls = timed(cycling(env.step, bank), target_s, repeats, warm_s=0.5)
    return {
        "bench": "peer",
        "peer": "vmas_flocking",
        "version": version("vmas"),
        "torch": torch.__version__,
        "n_robots": n,
        **rates(n, per, times, calls),
    }


def bench_mpe2_spread(n: int, target_s: float, repeats: int, seed: int = 0) -> dict[str, Any]:
    """One row timing ``step()`` of MPE2's simple_spread with ``n`` agents (continuous random
    actions): the median of ``repeats`` repeats of about ``target_s`` s."""
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=n, continuous_actions=True, max_cycles=10**9)
    env.reset(seed=seed)
    agents = list(env.agents)
    for k, a in enumerate(agents):
        env.action_space(a).seed(seed + k)
    bank = [{a: env.action_space(a).sample() for a in agents} for _ in range(16)]
    per, times, calls = timed(cycling(env.step, bank), target_s, repeats, warm_s=0.5)
    return {
        "bench": "peer",
        "peer": "mpe2_simple_spread",
        "version": version("mpe2"),
        "n_robots": n,
        **rates(n, per, times, calls),
    }


def bench_sb3_supersuit_mpe2(
    n: int, timesteps: int, repeats: int, seed: int = 0, n_steps: int = 2048, batch_size: int = 64
) -> dict[str, Any]:
    """PPO ``learn()`` through SuperSuit on MPE2 simple_spread (the PettingZoo tutorial
    route), SB3 defaults, one torch thread, as ``bench --ppo`` times ours. SuperSuit's
    ``ConcatVecEnv`` has no ``seed``, so PPO(seed=...) fails; the wrapper's ``seed`` is
    patched to reset with the seed (``training.sb3.supersuit_route`` explains the fault)."""
    import supersuit as ss
    import torch
    from mpe2 import simple_spread_v3
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    torch.set_num_threads(1)

    def patched_seed(self: Any, seed: int | None = None) -> list[int | None]:
        if seed is not None:
            self.venv.reset(seed=seed)
        return [seed] * self.num_envs

    SB3VecEnvWrapper.seed = patched_seed

    def make() -> Any:
        env = simple_spread_v3.parallel_env(N=n, continuous_actions=True, max_cycles=25)
        env = ss.pettingzoo_env_to_vec_env_v1(env)
        return ss.concat_vec_envs_v1(env, 1, num_cpus=0, base_class="stable_baselines3")

    return {
        "bench": "peer_ppo",
        "what": "SuperSuit + MPE2 simple_spread",
        "n_robots": n,
        **time_ppo_learn(make, n, timesteps, repeats, seed, n_steps, batch_size),
        "torch_threads": 1,
    }


PEERS: dict[str, Callable[..., dict[str, Any]]] = {
    "vmas_flocking": bench_vmas_flocking,
    "mpe2_simple_spread": bench_mpe2_spread,
    "sb3_supersuit_mpe2": bench_sb3_supersuit_mpe2,
}


def _positive(kind: type[int] | type[float]) -> Callable[[str], Any]:
    """An argparse type: a finite ``kind`` > 0 (``swarm_env.clitools`` is not imported here,
    see the module docstring)."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not (0 < value < float("inf")):
            what = "an int" if kind is int else "a finite number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {what} > 0")
        return value

    return parse


def main(argv: Sequence[str] | None = None) -> int:
    """Time one peer; print its JSON row (with ``"skipped"`` if the peer is not installed)."""
    p = argparse.ArgumentParser(prog="python -m training.bench.peers", description=__doc__)
    p.add_argument("--peer", choices=sorted(PEERS), required=True)
    p.add_argument("--n", type=_positive(int), required=True)
    p.add_argument("--repeats", type=_positive(int), default=3)
    p.add_argument("--target-s", type=_positive(float), default=1.5)
    p.add_argument("--timesteps", type=_positive(int), default=20000, help="PPO peer only")
    p.add_argument("--n-steps", type=_positive(int), default=2048, help="PPO peer only")
    p.add_argument("--batch-size", type=_positive(int), default=64, help="PPO peer only")
    args = p.parse_args(argv)
    try:
        if args.peer == "sb3_supersuit_mpe2":
            out = bench_sb3_supersuit_mpe2(
                args.n,
                args.timesteps,
                args.repeats,
                n_steps=args.n_steps,
                batch_size=args.batch_size,
            )
        else:
            out = PEERS[args.peer](args.n, args.target_s, args.repeats)
    except ImportError as e:
        out = {"bench": "peer", "peer": args.peer, "n_robots": args.n, "skipped": str(e)}
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
