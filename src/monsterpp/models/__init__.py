"""The model tree: compositions over one base of parts, the factory, checkpoints, the memory model.

Imports: weights, mono, volume, refine, layers, io, core.
"""

from .common import StereoOutput
from .monster import MonSter
from .mvs import MonSterMVS, MVSOutput

__all__ = ["MonSter", "MonSterMVS", "MVSOutput", "StereoOutput"]
