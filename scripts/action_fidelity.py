"""How closely learned models reproduce the rules' actions, on the rules' own episode.

The rule policy drives one episode; at every step each model is asked what it would do on
the very same observations (deterministic actions), and the script prints, over all robots
and steps, the mean move along G (the x axis of each robot's frame with the default
``frame="goal"``), the mean across G, the mean norm (each action capped at norm 1, as the
env applies it), and each model's error against the
rules: its mean along G (a bias: negative means slower than the rules) and its RMSE per
axis. The models never act, so every model is scored on the same states.

    python scripts/action_fidelity.py --scenario open --steps 600 \\
        light_s0=docs/results/models/fig7_regularised_light_s0 \\
        light_s1=docs/results/models/fig7_regularised_light_s1

Each model is ``NAME=PATH`` (a run folder or a model zip, as ``model:PATH`` in
``swarm-env evaluate``). Needs the ``train`` extra (torch, SB3); the threads are set to 1.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", metavar="NAME=PATH")
    parser.add_argument("--scenario", default="open")
    parser.add_argument("--n-robots", type=int, default=100)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--seed", type=int, default=101)
    args = parser.parse_args(argv)
    named = []
    for item in args.models:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            parser.error(f"give each model as NAME=PATH, got {item!r}")
        named.append((name, path))
    if args.steps < 1 or args.n_robots < 1:
        parser.error("--steps and --n-robots must be >= 1")

    import torch

    torch.set_num_threads(1)
    from baselines import LeeChongPolicy
    from swarm_env import flocking_v0
    from training.evaluation.specs import policy_from_spec

    env = flocking_v0.parallel_env(
        scenario=args.scenario, n_robots=args.n_robots, max_cycles=args.steps
    )
    obs, _ = env.reset(seed=args.seed)
    rules = LeeChongPolicy(env)
    try:
        models = {name: policy_from_spec(f"model:{path}")(env) for name, path in named}
    except (FileNotFoundError, ValueError) as e:
        parser.error(str(e))
    actions: dict[str, list[np.ndarray]] = {"rules": [], **{name: [] for name in models}}

    def moves(action: dict[str, np.ndarray]) -> np.ndarray:
        """The actions as the env applies them: each capped at norm 1 (SB3 clips each
        component to [-1, 1], so a model's action may be up to √2 long)."""
        a = np.array(list(action.values()), dtype=float)
        return a / np.maximum(np.hypot(a[:, 0], a[:, 1]), 1.0)[:, None]

    while env.agents:
        chosen = rules(obs)
        actions["rules"].append(moves(chosen))
        for name, model in models.items():
            actions[name].append(moves(model(obs)))
        obs, *_ = env.step(chosen)
    stacked = {name: np.concatenate(a) for name, a in actions.items()}
    reference = stacked["rules"]
    print(
        f"{args.scenario}, {args.n_robots} robots, seed {args.seed}, {len(actions['rules'])} "
        f"steps of the rules; actions in units of max_step"
    )
    print(
        "| policy | along G | across G | norm | error along G (mean) | RMSE along | RMSE across |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, a in stacked.items():
        row = f"| {name} | {a[:, 0].mean():.3f} | {a[:, 1].mean():.3f} | "
        row += f"{np.hypot(a[:, 0], a[:, 1]).mean():.3f} | "
        if name == "rules":
            print(row + "— | — | — |")
            continue
        err = a - reference
        rmse = np.sqrt((err**2).mean(axis=0))
        print(row + f"{err[:, 0].mean():+.3f} | {rmse[0]:.3f} | {rmse[1]:.3f} |")


if __name__ == "__main__":
    main()
