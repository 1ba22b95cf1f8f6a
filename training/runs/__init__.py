"""What every training backend shares: a run's configuration, folder and clean stop.

The configuration is validated, the folder holds ``status.json``, and the stop on a signal is
clean. (Reading an SB3 checkpoint is ``training.sb3.checkpoints``.)

- ``training.runs.config``: ``TrainConfig``, loaded from TOML and flags, validated.
- ``training.runs.folder``: a run's folder, its files and its ``status.json``.
- ``training.runs.signals``: SIGINT/SIGTERM and the clean stop.
- ``training.runs.interrupts``: what a stop writes to ``status.json``, for every backend.

Nothing here imports an optional extra.
"""
