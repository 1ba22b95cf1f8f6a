"""Scoring any policy on the paper's measures, with no optional extra imported at module load.

- ``training.evaluation.specs``: a policy spec (``rules``, ``model:DIR``, ``rllib:DIR``...) to
  a policy, and the guard that names a policy when it breaks.
- ``training.evaluation.aliases``: ``NAME=SPEC``, training seeds of one method, short labels.
- ``training.evaluation.harness``: episodes over policies, scenarios and seeds, and their
  statistics (bootstrap intervals, IQM across training seeds).
- ``training.evaluation.report``: tables (terminal, markdown, CSV, JSON) and plots.

This package re-exports the public names of the four, and the metric table of
``swarm_env.registry``: ``from training.evaluation import evaluate_policies``.
"""

from baselines.base import PolicyError
from baselines.simple import RandomPolicy, ZeroPolicy
from swarm_env.episode import Policy, PolicyFactory
from swarm_env.registry import (
    EPISODE_METRICS,
    EpisodeMetric,
    episode_metrics,
    register_metric,
    registered_metric,
    unregister_metric,
)
from training.evaluation.aliases import (
    PolicyArg,
    PolicyPlan,
    plan_policies,
    short_labels,
    split_alias,
)
from training.evaluation.harness import (
    AGGREGATE_METHOD,
    CI_METHOD,
    DEFAULT_RESAMPLES,
    DEFAULT_SEEDS,
    EvaluationResults,
    MetricSummary,
    SpecFactory,
    bootstrap_ci,
    evaluate_policies,
    iqm,
    iqm_ci,
)
from training.evaluation.report import (
    TB_REWARD_TAG,
    format_markdown,
    format_text,
    plot_fig8,
    plot_learning_curves,
    plot_metrics,
    read_learning_curves,
    seed_table_rows,
    source_commit,
    table_rows,
    write_csv,
    write_outputs,
)
from training.evaluation.specs import (
    BUILTIN_POLICIES,
    MODEL_PREFIX,
    OBSERVATION_KEYS,
    CheckedPolicy,
    builtin_policy,
    checked_factory,
    model_policy,
    observation_mismatch,
    policy_from_spec,
    policy_name,
    read_run_config,
    resolve_model_path,
    spec_fingerprint,
)

__all__ = [
    "AGGREGATE_METHOD",
    "BUILTIN_POLICIES",
    "CI_METHOD",
    "DEFAULT_RESAMPLES",
    "DEFAULT_SEEDS",
    "EPISODE_METRICS",
    "MODEL_PREFIX",
    "OBSERVATION_KEYS",
    "TB_REWARD_TAG",
    "CheckedPolicy",
    "EpisodeMetric",
    "EvaluationResults",
    "MetricSummary",
    "Policy",
    "PolicyArg",
    "PolicyError",
    "PolicyFactory",
    "PolicyPlan",
    "RandomPolicy",
    "SpecFactory",
    "ZeroPolicy",
    "bootstrap_ci",
    "builtin_policy",
    "checked_factory",
    "episode_metrics",
    "evaluate_policies",
    "format_markdown",
    "format_text",
    "iqm",
    "iqm_ci",
    "model_policy",
    "observation_mismatch",
    "plan_policies",
    "plot_fig8",
    "plot_learning_curves",
    "plot_metrics",
    "policy_from_spec",
    "policy_name",
    "read_learning_curves",
    "read_run_config",
    "register_metric",
    "registered_metric",
    "resolve_model_path",
    "seed_table_rows",
    "short_labels",
    "source_commit",
    "spec_fingerprint",
    "split_alias",
    "table_rows",
    "unregister_metric",
    "write_csv",
    "write_outputs",
]
