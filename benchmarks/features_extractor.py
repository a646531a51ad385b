"""The SB3 feature extractor every shipped RL checkpoint runs, at an import path that stays put.

A saved SB3 model pickles its ``policy_kwargs``, so ``features_extractor_class`` is stored as a
module path plus a class name and must stay importable there for the checkpoint to load. New
checkpoints record ``benchmarks.features_extractor.BoundsScaledExtractor``; the ones trained before
this module existed record ``benchmarks.train.BoundsScaledExtractor``, which :mod:`benchmarks.train`
re-exports (the same class). This module depends on torch, gymnasium, numpy and SB3 only, so the
training script can move without breaking a checkpoint.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = ["BoundsScaledExtractor"]


class BoundsScaledExtractor(BaseFeaturesExtractor):
    """Affine map of a bounded Box observation onto [-1, 1] with the space's own bounds (no
    learned or running statistics, so the saved model takes the raw env observation)."""

    def __init__(self, observation_space: spaces.Box) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise TypeError(f"BoundsScaledExtractor needs a 1-D Box observation space, got {observation_space}")
        low = np.asarray(observation_space.low, dtype=np.float64)
        high = np.asarray(observation_space.high, dtype=np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise ValueError("BoundsScaledExtractor needs finite bounds with high > low in every entry")
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]))
        # Buffers (not parameters): moved with the module, stored in the state dict, never trained.
        self.register_buffer("center", torch.as_tensor((high + low) / 2, dtype=torch.float32))
        self.register_buffer("half_range", torch.as_tensor((high - low) / 2, dtype=torch.float32))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """(observation - centre) / half range, in float32."""
        return (observations.float() - self.center) / self.half_range
