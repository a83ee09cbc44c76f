"""Iterative refinement: ConvGRU update blocks (stereo-only and mutual SGA/MGR) and the
final full-resolution residual refinement."""

from .update import MotionEncoder, DualMotionEncoder, MultiLevelUpdateBlock
from .remp import ResidualRefinement
from .warp import disp_warp

__all__ = ["MotionEncoder", "DualMotionEncoder", "MultiLevelUpdateBlock", "ResidualRefinement", "disp_warp"]
