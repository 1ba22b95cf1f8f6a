"""Training recipes for swarm_env; the subpackages below are the map.

- ``training.runs``: what every backend shares: the run's config (``TrainConfig``), its
  folder and ``status.json``, checkpoints, clean stops on SIGINT/SIGTERM.
- ``training.sb3``: Stable-Baselines3 (the ``train`` extra): ``FlockingVecEnv``, the PPO
  trainer, callbacks, the attention extractor, shared exploration, imitation, residual
  policies, the SuperSuit route.
- ``training.rllib``: RLlib (the ``rllib`` extra): PPO config, training run, checkpoint policy.
- ``training.torchrl``: TorchRL (the ``torchrl`` extra) and BenchMARL (``benchmarl``).
- ``training.evaluation``: policy specs, the evaluation harness and its statistics, the
  report of ``swarm-env evaluate``.
- ``training.leaderboard``: ``swarm-env leaderboard``, every controller on every scenario.
- ``training.bench``: ``swarm-env bench``, speed measured side by side with the peers.
- ``training.commands``: the ``swarm-env`` commands' argument parsing and ``main``.

``training.features`` stays importable: the committed model zips pickle
``training.features.NeighborAttentionExtractor`` (now in ``training.sb3.features``).

``import swarm_env`` and ``import training`` never import torch, SB3, Ray, TorchRL or
BenchMARL; each extra is imported only inside its own subpackage (the import contracts in
pyproject.toml check this).
"""
