"""MonSter++: stereo matching with monocular depth priors."""

__version__ = "0.1.0"
