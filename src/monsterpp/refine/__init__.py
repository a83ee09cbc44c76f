"""Iterative refinement: ConvGRU update blocks (stereo-only and mutual SGA/MGR), the final refinement.

Imports: layers.
"""

from .remp import ResidualRefinement
from .update import CoarseToFineUpdateBlock, DualMotionEncoder, MonoAwareMotionEncoder, MotionEncoder, MultiLevelUpdateBlock
from .warp import disp_warp

__all__ = ["CoarseToFineUpdateBlock", "MonoAwareMotionEncoder", "MotionEncoder", "DualMotionEncoder", "MultiLevelUpdateBlock", "ResidualRefinement", "disp_warp"]
