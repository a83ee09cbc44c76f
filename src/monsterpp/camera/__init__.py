"""From cameras to 3-D: rectifying raw pairs, preflight checks, and the extra outputs of ``predict``.

* :mod:`monsterpp.camera.rectify`: :class:`~monsterpp.camera.rectify.StereoRectifier` (OpenCV
  conventions) and the mapping of results back onto the raw left image.
* :mod:`monsterpp.camera.preflight`: :func:`~monsterpp.camera.preflight.check_pair`.
* :mod:`monsterpp.camera.outputs`: confidence, depth and point-cloud files of a ``predict`` run
  (:class:`~monsterpp.camera.outputs.ExtraOptions`).

Calibration files are read by :mod:`monsterpp.data.calib`. Submodules import OpenCV only when used.
"""
