"""Shared pieces of the stereo augmentors: the default generator, the validity cap, types."""

from __future__ import annotations

from typing import Any, Dict, Optional

import numpy as np

__all__ = ["DEFAULT_RNG", "MAX_VALID_DISP", "Sample", "RngLike", "as_rng"]

#: generator used when a call gets ``rng=None``
DEFAULT_RNG: np.random.Generator = np.random.default_rng()

#: dense GT with |d| >= this is invalid after augmentation (official loader rule)
MAX_VALID_DISP = 512.0

Sample = Dict[str, Any]
RngLike = Optional[np.random.Generator]


def as_rng(rng: RngLike) -> np.random.Generator:
    """``rng``, or :data:`DEFAULT_RNG` for ``None``; anything else is a clear ``TypeError``."""
    if rng is None:
        return DEFAULT_RNG
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
    return rng
