"""Building blocks shared by every model in the package.

Imports: nothing of the package.
"""

from .blocks import configure_inference, freeze_batchnorm, ConvNormAct, FeatureAttention, UpConcat, DispHead, ConvGRU, pool2x, resize_to

__all__ = ["configure_inference", "freeze_batchnorm", "ConvNormAct", "FeatureAttention", "UpConcat", "DispHead", "ConvGRU", "pool2x", "resize_to"]
