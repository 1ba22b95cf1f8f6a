"""Stable-Baselines3 (the ``train`` extra): the only subpackage that imports SB3 or SuperSuit.

- ``training.sb3.vec_env``: ``FlockingVecEnv``, a native SB3 ``VecEnv`` with parameter sharing.
- ``training.sb3.trainer``: PPO on ``FlockingVecEnv`` in a run folder.
- ``training.sb3.callbacks``: reward terms, the paper's measures, progress, checkpoints, stops.
- ``training.sb3.features``: ``NeighborAttentionExtractor`` (also importable as
  ``training.features``, the path the committed model zips pickle).
- ``training.sb3.exploration``, ``training.sb3.imitation``, ``training.sb3.residual``: shared
  exploration, imitation of the rules (DAgger), residual policies.
- ``training.sb3.supersuit_route``: the PettingZoo tutorial route through SuperSuit, fixed.
"""
