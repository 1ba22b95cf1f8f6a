"""``swarm-env leaderboard``: every controller on every scenario, and under noise and failures.

The modules: ``plan`` (the TOML plan, checked), ``episodes`` (the episodes file and the
episodes to run), ``page`` (tables, curves, claims, the page); the command is
``training.commands.leaderboard``. This package re-exports their public names.

One committed command writes ``docs/leaderboard.md``. What it runs is a TOML plan
(``configs/leaderboard.toml``):

- ``[[controller]]``: a name and its policy specs (``training.evaluation.specs``: ``rules``,
  ``rules:READING``, ``olfati-saber``, ``model:PATH`` ...). One spec is one policy, scored by
  its mean over the evaluation seeds with a percentile-bootstrap interval; two or more specs
  are the training seeds of one method, scored by the IQM across them with rliable's
  stratified bootstrap interval (``training.evaluation.harness``, as ``swarm-env evaluate`` does);
- ``scenarios``, ``seeds`` and ``[env]``: the main table, every controller on every scenario;
- ``[[robustness]]``: one env option (``obs_noise``, ``failure_rate`` ...) swept over
  ``levels`` on one scenario, with its own ``[robustness.env]``; each gives a plot of every
  curve metric against the level, one line per controller;
- ``[[claim]]``: a claim of the paper, judged from a robustness curve of one controller
  (``judge_claim`` says the rule).

Every episode is one ``EpisodeTask`` of the evaluation harness (a fresh env, the policy
acting through the PettingZoo API, ``episode_metrics`` of its record). Each finished
episode is appended to ``OUT/episodes.jsonl``, keyed by its spec, scenario, env keywords,
seed and recording interval, so a run stopped by the end of a session goes on where it
stopped when the same command runs again: the episodes on file are not run twice
(``--fresh`` ignores them). A learned model's row also records the SHA-256 of the file it
loaded (``spec_fingerprint``): a row whose model file has changed since is stale, is left
out of the page and runs again. The page is built from that file alone, so ``--page-only``
rebuilds it without running anything. The episodes run here, in ``--jobs`` local processes
or on Ray (``--ray-address``, ``baselines.fanout``); the seeds fix every episode, so the file
is the same whichever way they ran.

What it checks, before any episode runs or any file is written (a mistake is one line
naming the plan file, the entry and the key, or the episodes file and its line; exit 2):

- the plan's values (``plan_from_dict``: a table of keys per section, each read with
  ``swarm_env.checks``): types, NaN, a bool for a number, thresholds out of range;
- its outputs (``check_outputs``): ``out`` a folder that can be written, the episodes
  file and the plots no folders, the page a file of its own in a folder that can be made;
- every row on file (``read_episodes``): UTF-8, a JSON object with a string key, each
  metric the page reads present, every metric a finite number or null. It checks them
  again after the episodes run, before the first plot is written.

Each row is appended by one ``os.write`` of its whole line. A process killed inside that
write leaves a partial last line: it is left out and said; the next command that runs
episodes removes it (``mend_tail``) and runs that episode again.
"""

from training.leaderboard.episodes import (
    NEWLINE,
    ModelChanged,
    Pending,
    episode_key,
    leaderboard_episode,
    mend_tail,
    page_metrics,
    pending_episodes,
    read_episodes,
    run_pending,
    spec_fingerprint,
    stale_episodes,
)
from training.leaderboard.page import (
    best_rows,
    cell_text,
    curve,
    format_page,
    judge_claim,
    plot_axis,
    scenario_table,
    score,
)
from training.leaderboard.plan import (
    CLAIM_METRICS,
    EPISODES_FILE,
    Axis,
    Check,
    Claim,
    Controller,
    Plan,
    canonical_env,
    load_plan,
    plan_from_dict,
    utf8_text,
)

__all__ = [
    "CLAIM_METRICS",
    "EPISODES_FILE",
    "NEWLINE",
    "Axis",
    "Check",
    "Claim",
    "Controller",
    "ModelChanged",
    "Pending",
    "Plan",
    "best_rows",
    "canonical_env",
    "cell_text",
    "curve",
    "episode_key",
    "format_page",
    "judge_claim",
    "leaderboard_episode",
    "load_plan",
    "mend_tail",
    "page_metrics",
    "pending_episodes",
    "plan_from_dict",
    "plot_axis",
    "read_episodes",
    "run_pending",
    "scenario_table",
    "score",
    "spec_fingerprint",
    "stale_episodes",
    "utf8_text",
]
