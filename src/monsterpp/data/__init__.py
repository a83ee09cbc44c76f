"""Training data: datasets, augmentation, generated scenes, the cameras of multi-view scenes.

Imports: io, core.
"""
