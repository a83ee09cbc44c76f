"""Monocular depth branch: DINOv2 ViT encoder and Depth Anything V2 DPT heads."""

from .dinov2 import DinoVisionTransformer, VIT_CONFIGS, build_vit
from .dpt import DPTHead, DPTFeatureHead, DPT_CONFIGS, INTERMEDIATE_LAYERS
from .branch import MonoBranch
from .align import align_scale_shift

__all__ = [
    "DinoVisionTransformer", "VIT_CONFIGS", "build_vit", "DPTHead", "DPTFeatureHead", "DPT_CONFIGS",
    "INTERMEDIATE_LAYERS", "MonoBranch", "align_scale_shift",
]
