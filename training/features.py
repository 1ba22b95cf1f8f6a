"""The old home of ``NeighborAttentionExtractor``, kept importable: the committed model zips
pickle ``training.features.NeighborAttentionExtractor``. The code is in
``training.sb3.features``; this module re-exports it (the same objects)."""

from training.sb3.features import NeighborAttentionExtractor, pad_observations

__all__ = ["NeighborAttentionExtractor", "pad_observations"]
