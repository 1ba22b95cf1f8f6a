"""Training recipes for swarm_env with Stable-Baselines3 (the ``train`` extra).

Modules (import them directly; this package imports nothing heavy on its own):

- ``training.vec_env``: ``FlockingVecEnv``, a native SB3 ``VecEnv`` with parameter sharing.
- ``training.supersuit_route``: the PettingZoo tutorial route through SuperSuit, fixed.
- ``training.config``: ``TrainConfig``, loaded from TOML and flags, validated.
- ``training.train``: ``main(argv)``, PPO on ``FlockingVecEnv`` (``swarm-env train``): run
  folders with a ``status.json``, checkpoints, resume as continuation or branch, clean stops
  on SIGINT/SIGTERM.
- ``training.evaluate``: scores policies on the paper's metrics (``swarm-env evaluate``).
- ``training.bench``, ``training.peers``: speed measurements (``swarm-env bench``).

``import swarm_env`` never imports torch or SB3; only these modules do.
"""
