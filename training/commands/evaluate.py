"""``swarm-env evaluate``: one evaluation harness for any policy, from the command line.

Every policy (the rule controller, a learned SB3 model, a random or zero comparator, or any
callable a user brings) is run through the PettingZoo API only, on the same seeds, and
scored on the paper's metrics with a bootstrap confidence interval over seeds. The work is
split by what it does:

- ``training.evaluation.specs``: policy specs (``rules``, ``model:PATH`` ...) -> factories;
- ``training.evaluation.aliases``: ``NAME=SPEC`` names, training seeds of one method, plot labels;
- ``training.evaluation.harness``: ``evaluate_policies``, the metrics, the bootstrap over evaluation
  seeds and the IQM across training seeds;
- ``training.evaluation.report``: the tables, CSV/JSON files and plots (``write_outputs``);
- this module: the command (flags, checks, ``main``).

Python API (``training.evaluation`` re-exports the public names of the four)::

    from training.evaluation import evaluate_policies, builtin_policy
    results = evaluate_policies(
        {"rules": builtin_policy("rules"), "zero": builtin_policy("zero")},
        scenarios=["open"], seeds=range(5), env_kwargs={"n_robots": 30, "max_cycles": 200},
    )
    results.get("rules", "open", "final_goal_progress")  # MetricSummary(mean, low, high, n)

A policy factory is ``factory(env) -> policy``, ``policy(obs_dict) -> action_dict`` (the
contract of ``swarm_env.episode.Policy``). If the policy has a callable ``seed``
attribute, the harness calls ``policy.seed(episode_seed)`` before the episode, so a
stochastic policy is reproducible per episode whatever the order the episodes run in.

The command checks every input before the first episode (policy specs and model files,
scenarios, seeds, env values, the bootstrap's settings, ``--jobs``/``--ray-address``,
``--tb-logdir`` and ``--out``), so a mistake costs nothing and leaves nothing behind.

``--jobs N`` runs the episodes in N local processes, ``--ray-address ADDR`` as Ray tasks
(``baselines.fanout``); each policy reaches the workers as its spec and is rebuilt there
(``SpecFactory``), and each episode's seed is fixed here, so the tables, files and plots
are the same as in one process.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from baselines.fanout import (
    RAY_ADDRESS_HELP,
    FanOutError,
    Interrupted,
    TaskError,
    check_mode,
    failure_text,
)
from swarm_env import flocking_v0
from swarm_env.clitools import (
    CommandError,
    Parser,
    add_output_arguments,
    add_robustness_arguments,
    check_targets,
    distinct,
    nonnegative_int,
    output_dir,
    positive_float,
    positive_int,
    robustness_kwargs,
)
from swarm_env.episode import PolicyFactory
from swarm_env.params import ACTIVATIONS, FRAMES, NEIGHBORS_ALL, FlockingParams
from swarm_env.scenarios import SCENARIOS, scenario_name
from training.evaluation.aliases import (
    plan_policies,
)
from training.evaluation.harness import (
    DEFAULT_RESAMPLES,
    DEFAULT_SEEDS,
    PolicyFileChanged,
    SpecFactory,
    evaluate_policies,
    require_rliable,
)
from training.evaluation.report import (
    TB_REWARD_TAG,
    format_text,
    output_names,
    plot_learning_curves,
    read_learning_curves,
    source_commit,
    write_outputs,
)
from training.evaluation.specs import (
    BUILTIN_POLICIES,
    MODEL_PREFIX,
    PUSH_PREFIX,
    RULES_PREFIX,
    PolicyError,
    checked_factory,
)

ENV_OPTIONS = ("sensing_radius", "activation", "frame", "n_neighbors", "n_lidar_rays")
"""The env parameters the command passes on when given (the rest are the env defaults)."""


def _confidence(text: str) -> float:
    """An argparse type: a number strictly between 0 and 1."""
    value = positive_float(text)
    if value >= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number in (0, 1)")
    return value


def neighbor_count(text: str) -> int | str:
    """The argparse type of ``--n-neighbors``: an int >= 1 (FlockingParams checks its range), or
    ``"all"`` (K = n_robots − 1, as the env's ``n_neighbors="all"``)."""
    if text.strip().lower() == NEIGHBORS_ALL:
        return NEIGHBORS_ALL
    try:
        return positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an int >= 1 or {NEIGHBORS_ALL!r}"
        ) from None


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``swarm-env evaluate`` (one-line errors, exit status 2)."""
    p = Parser(
        prog="swarm-env evaluate",
        description=(
            "Score policies on the paper's metrics over several scenarios and seeds: mean and "
            "95% percentile-bootstrap CI over the evaluation seeds, and for a method of several "
            "training seeds (NAME=model:PATH given more than once) the IQM across them with a "
            "stratified bootstrap CI (rliable), as a table, markdown, CSV, JSON and plots."
        ),
        epilog=(
            "policies: "
            + "; ".join(f"{k}: {v.description}" for k, v in BUILTIN_POLICIES.items())
            + f"; {RULES_PREFIX}READING: the rules under a named reading of baselines.READINGS"
            + f"; {RULES_PREFIX}KEY=VALUE,...: the rules with ControllerChoices set"
            + f"; {PUSH_PREFIX}C: the rules plus a push of C x max_step along G (baselines.push)"
            + "; "
            + " / ".join(f"{k}:KEY=VALUE,..." for k, v in BUILTIN_POLICIES.items() if v.tunable)
            + ": a comparator with parameters set (docs/comparators.md)"
            + f"; {MODEL_PREFIX}PATH or PATH.zip: a saved SB3 model (or a run folder with "
            "model.zip); NAME=POLICY: the same, named NAME in tables and plots; one NAME for "
            "several models: the training seeds of one method. --jobs N: N local processes; "
            "--ray-address: Ray tasks (the model paths must exist on every node); the results "
            "are the same. Exit status: 0 ok; 1 a policy broke the API (or an episode failed) "
            "during an episode; 2 a "
            "bad input (unknown policy or scenario, missing model file, bad seed or env value, "
            "an --out that cannot be written, a policy that cannot be built for the env), "
            "found before any episode runs."
        ),
    )
    p.add_argument(
        "--policies",
        nargs="+",
        default=["rules", "random", "zero"],
        metavar="POLICY",
        help="default: rules random zero; e.g. attn=model:runs/a_s0 attn=model:runs/a_s1 rules "
        "rules:hybrid (the rules under a named reading of baselines.READINGS)",
    )
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["open", "fig7"],
        metavar="SCENARIO",
        help=f"from {sorted(SCENARIOS)} (default: open fig7)",
    )
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument(
        "--seeds", nargs="+", type=nonnegative_int, default=None, help="default: 0 1 2 3 4"
    )
    seeds.add_argument("--n-seeds", type=positive_int, default=None, help="use seeds 0 .. n-1")
    p.add_argument("--n-robots", type=positive_int, default=100)
    p.add_argument("--max-cycles", type=positive_int, default=1000, help="steps per episode")
    p.add_argument("--sensing-radius", type=positive_float, default=None, help="SB (3.5 d_u)")
    p.add_argument("--activation", default=None, choices=ACTIVATIONS)
    p.add_argument("--frame", default=None, choices=FRAMES)
    add_robustness_arguments(p)
    p.add_argument(
        "--n-neighbors",
        type=neighbor_count,
        default=None,
        help=f"K (match a model's), or {NEIGHBORS_ALL!r}: K = n_robots - 1",
    )
    p.add_argument("--n-lidar-rays", type=positive_int, default=None, help="L (match a model's)")
    p.add_argument(
        "--record-every", type=positive_int, default=1, help="record metrics every k steps"
    )
    p.add_argument("--resamples", type=positive_int, default=DEFAULT_RESAMPLES, help="bootstrap")
    p.add_argument("--confidence", type=_confidence, default=0.95, help="CI level, in (0, 1)")
    p.add_argument("--ci-seed", type=nonnegative_int, default=0, help="bootstrap generator seed")
    p.add_argument("--tb-logdir", type=Path, default=None, help="plot learning curves from it")
    p.add_argument(
        "--jobs", type=positive_int, default=1, help="episodes run in this many local processes"
    )
    p.add_argument("--ray-address", default=None, metavar="ADDR", help=RAY_ADDRESS_HELP)
    add_output_arguments(p, "runs/evaluate")
    p.add_argument("--no-plots", action="store_true", help="write tables and data only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


class Inputs(NamedTuple):
    """The command's inputs, every one checked: what ``main`` runs the evaluation on."""

    factories: dict[str, PolicyFactory]
    methods: dict[str, list[str]]
    labels: dict[str, str]
    scenarios: list[str]
    seeds: list[int]
    env_kwargs: dict[str, Any]
    out: Path


def check_inputs(args: argparse.Namespace) -> Inputs:
    """Check every input before any episode runs; ``CommandError`` (one line) on the first
    bad one. Loads the models, and builds each policy once on the first scenario's env, so
    a model that does not fit the env (e.g. another observation size) is a bad input too."""
    if len(set(args.policies)) != len(args.policies):
        raise CommandError(f"--policies: a policy is named twice: {args.policies}")
    try:
        check_mode(args.jobs, args.ray_address)
    except FanOutError as e:
        raise CommandError(str(e)) from None
    distinct(args.scenarios, "--scenarios")  # a repeat would replace its own records
    try:
        for scenario in args.scenarios:
            scenario_name(scenario, "--scenarios")
    except ValueError as e:
        raise CommandError(str(e)) from None
    seeds = (
        list(range(args.n_seeds))
        if args.n_seeds is not None
        else (args.seeds if args.seeds is not None else list(DEFAULT_SEEDS))
    )
    distinct(seeds, "--seeds")  # a repeated seed would weigh twice in every mean
    if args.tb_logdir is not None and not args.tb_logdir.is_dir():
        raise CommandError(f"--tb-logdir {str(args.tb_logdir)!r} is not a folder")
    env_kwargs: dict[str, Any] = {"n_robots": args.n_robots, "max_cycles": args.max_cycles}
    env_kwargs.update({k: getattr(args, k) for k in ENV_OPTIONS if getattr(args, k) is not None})
    env_kwargs.update(robustness_kwargs(args))
    try:
        for s in args.scenarios:
            FlockingParams.from_kwargs(**env_kwargs, scenario=s)
    except (TypeError, ValueError) as e:
        raise CommandError(str(e)) from None
    try:
        plan = plan_policies(args.policies)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None
    if plan.methods:
        try:
            require_rliable()
        except ImportError as e:
            raise CommandError(str(e)) from None
    out = output_dir(args.out or Path("runs/evaluate"), overwrite=args.overwrite)
    curves = ["learning_curves.png"] if args.tb_logdir is not None and not args.no_plots else []
    names = output_names(args.scenarios, not args.no_plots, aggregate=bool(plan.methods))
    check_targets(out, [*names, *curves])
    try:
        # Built here to check them; a worker process rebuilds each from its spec, and only
        # from the file checked here (SpecFactory.fingerprint, taken around this build).
        factories: dict[str, PolicyFactory] = {}
        for p in plan.policies:
            spec_factory = SpecFactory(p.spec)
            spec_factory.build()
            factories[p.name] = spec_factory
        probe = flocking_v0.parallel_env(**env_kwargs, scenario=args.scenarios[0])
        try:
            for name, factory in factories.items():
                checked_factory(name, factory, seeds[0])(probe)
        finally:
            probe.close()
    except (FileNotFoundError, ValueError) as e:  # PolicyError is a ValueError
        raise CommandError(str(e)) from None
    return Inputs(
        factories, plan.methods, plan.labels, list(args.scenarios), seeds, env_kwargs, out
    )


def write_learning_curves(logdir: Path, out: Path) -> list[Path]:
    """The learning-curve plot of the TensorBoard runs under ``logdir``, if it has any."""
    curves = read_learning_curves(logdir)
    if curves:
        return [plot_learning_curves(curves, out / "learning_curves.png")]
    print(
        f"swarm-env evaluate: no '{TB_REWARD_TAG}' scalars under {logdir}; no learning-curve plot",
        file=sys.stderr,
    )
    return []


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-env evaluate``. Returns 0 on success, 1 if a policy broke the API (one line
    naming it), a worker refused a model file that changed after it was checked (one line
    naming it) or an episode failed otherwise (its traceback, then one line naming it);
    128 + the signal's number (143) if SIGTERM stopped the episodes (SIGINT: 130, from
    ``swarm_env.cli``), with every worker stopped; nothing is written then. Raises
    ``CommandError`` for a bad input, Ray at ``--ray-address`` not reachable included
    (``swarm_env.cli.main`` prints it as one line and returns 2); argparse errors exit 2."""
    args = build_parser().parse_args(argv)
    inputs = check_inputs(args)
    try:
        results = evaluate_policies(
            inputs.factories,
            inputs.scenarios,
            inputs.seeds,
            inputs.env_kwargs,
            record_every=args.record_every,
            confidence=args.confidence,
            n_resamples=args.resamples,
            ci_seed=args.ci_seed,
            progress=not args.no_progress,
            methods=inputs.methods,
            labels=inputs.labels,
            jobs=args.jobs,
            ray_address=args.ray_address,
        )
    except PolicyError as e:  # a policy broke the API: the message says it all
        print(f"swarm-env evaluate: {e}", file=sys.stderr)
        return 1
    except PolicyFileChanged as e:  # a worker refused a model file changed since the check
        print(f"swarm-env evaluate: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:  # SIGTERM: the workers are stopped by now, nothing written
        print(f"swarm-env evaluate: {e}; nothing was written", file=sys.stderr)
        return e.exit_code
    except TaskError as e:  # anything else: a bug, shown with its traceback
        print(failure_text("swarm-env evaluate", e, (PolicyError,)), file=sys.stderr)
        return 1
    except FanOutError as e:  # Ray could not be reached: nothing ran
        raise CommandError(str(e)) from None
    print(format_text(results))
    words = sys.argv[1:] if argv is None else list(argv)
    provenance = {
        "command": shlex.join(["swarm-env", "evaluate", *words]),
        "commit": source_commit(),
    }
    written = write_outputs(results, inputs.out, plots=not args.no_plots, provenance=provenance)
    if args.tb_logdir is not None:
        written += write_learning_curves(args.tb_logdir, inputs.out)
    print(f"wrote {inputs.out}/: " + ", ".join(p.name for p in written))
    return 0


if __name__ == "__main__":
    from swarm_env.cli import main as cli_main

    sys.exit(cli_main(["evaluate", *sys.argv[1:]]))
