"""TorchRL (the ``torchrl`` extra) and BenchMARL (the ``benchmarl`` extra).

- ``training.torchrl.env``: ``FlockingTorchRLEnv``, a batched TorchRL env over the world
  arrays, and ``rollout_rate``.
- ``training.torchrl.benchmarl``: the BenchMARL tasks. docs/torchrl.md.
"""
