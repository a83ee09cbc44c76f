"""Monocular priors behind one interface: DINOv2 / Depth Anything (V1, V2), MiDaS BEiT, the alignment.

Imports: core.
"""

from .align import align_scale_shift
from .dinov2 import VIT_CONFIGS, DinoVisionTransformer, build_vit
from .dpt import DPT_CONFIGS, INTERMEDIATE_LAYERS, DPTFeatureHead, DPTHead
from .priors import PRIORS, DepthAnythingPrior, MidasPrior, MonoPrior, build_prior, prior_name

__all__ = [
    "DinoVisionTransformer", "VIT_CONFIGS", "build_vit", "DPTHead", "DPTFeatureHead", "DPT_CONFIGS",
    "INTERMEDIATE_LAYERS", "MonoPrior", "DepthAnythingPrior", "MidasPrior", "PRIORS", "build_prior", "prior_name",
    "align_scale_shift",
]
