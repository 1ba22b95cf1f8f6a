"""``swarm-env bench``: speed measured as medians of timed repeats, side by side with the
peer simulators (VMAS, MPE2, SuperSuit + SB3) in one run.

- ``training.bench.measure``: one measurement per configuration, each in a fresh interpreter.
- ``training.bench.timing``: the timing helpers (also used by the peers' timer).
- ``training.bench.peers``: the peers' timer, run in the peers' venv.
- ``training.bench.report``: markdown tables, ratios and the scaling plot.

The command (flags, plan, ``main``) is ``training.commands.bench``.
"""
