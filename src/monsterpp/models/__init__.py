"""Model compositions built from the package's parts."""

from .common import StereoOutput
from .monster import MonSter

__all__ = ["MonSter", "StereoOutput"]
