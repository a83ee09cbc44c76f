"""Cost volumes, their 3-D aggregation and the geometry-encoding lookup (stereo and multi-view).

Imports: layers, core.
"""

from .aggregation import Hourglass
from .cost import build_gwc_volume, build_local_gwc_volume, disparity_regression, hypothesis_mass, local_disparity_samples
from .geometry import GeometryEncodingVolume
from .homography import (depth_to_index, fill_unseen, homography_warp, index_to_depth, log_depth_hypotheses,
                         plane_sweep_variance, relative_pose, scale_intrinsics, variance_volume, warp_residual)

__all__ = ["build_gwc_volume", "build_local_gwc_volume", "local_disparity_samples", "disparity_regression",
           "hypothesis_mass", "Hourglass", "GeometryEncodingVolume",
           "depth_to_index", "fill_unseen", "homography_warp", "index_to_depth", "log_depth_hypotheses",
           "plane_sweep_variance", "relative_pose", "scale_intrinsics", "variance_volume", "warp_residual"]
