"""Iterative refinement: ConvGRU update blocks (stereo-only and mutual SGA/MGR) and the
final full-resolution residual refinement."""

from .remp import ResidualRefinement
from .update import CoarseToFineUpdateBlock, DualMotionEncoder, MonoAwareMotionEncoder, MotionEncoder, MultiLevelUpdateBlock
from .warp import disp_warp

__all__ = ["CoarseToFineUpdateBlock", "MonoAwareMotionEncoder", "MotionEncoder", "DualMotionEncoder", "MultiLevelUpdateBlock", "ResidualRefinement", "disp_warp"]
