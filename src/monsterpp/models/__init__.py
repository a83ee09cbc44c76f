"""Model compositions built from the package's parts."""

from .common import StereoOutput
from .monster import MonSter
from .mvs import MonSterMVS, MVSOutput

__all__ = ["MonSter", "MonSterMVS", "MVSOutput", "StereoOutput"]
