"""Scoring any policy on the paper's measures, with no optional extra imported at module load.

- ``training.evaluation.specs``: a policy spec (``rules``, ``model:DIR``, ``rllib:DIR``...) to
  a policy, and the guard that names a policy when it breaks.
- ``training.evaluation.aliases``: ``NAME=SPEC``, training seeds of one method, short labels.
- ``training.evaluation.harness``: episodes over policies, scenarios and seeds, and their
  statistics (bootstrap intervals, IQM across training seeds).
- ``training.evaluation.report``: tables (terminal, markdown, CSV, JSON) and plots.
"""
