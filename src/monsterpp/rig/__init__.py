"""The stereo rig: rectifying raw pairs and checking a pair before the network runs on it.

Imports: io, core.

* :mod:`monsterpp.rig.rectify`: :class:`~monsterpp.rig.rectify.StereoRectifier` (OpenCV conventions) and
  the mapping of results back onto the raw left image.
* :mod:`monsterpp.rig.preflight`: :func:`~monsterpp.rig.preflight.check_pair`.

Calibration files are read by :mod:`monsterpp.io.calib`; what a run writes from the results (depth,
point clouds) is :mod:`monsterpp.stream`. Submodules import OpenCV only when used.
"""
