"""Building blocks shared by every model in the package."""

from .blocks import ConvNormAct, FeatureAttention, UpConcat, DispHead, ConvGRU, pool2x, resize_to

__all__ = ["ConvNormAct", "FeatureAttention", "UpConcat", "DispHead", "ConvGRU", "pool2x", "resize_to"]
