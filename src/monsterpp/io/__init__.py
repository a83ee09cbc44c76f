"""Files and messages in and out: formats, ground-truth encodings, point clouds, video, calibration, colours.

Imports: core.

Image and disparity formats (:mod:`~monsterpp.io.formats`), the datasets' ground-truth encodings, EXR, point
clouds, video files, calibration files, colour maps (:mod:`~monsterpp.io.viz`), disparity to depth and points
(:mod:`~monsterpp.io.depth`); ROS bags and messages (:mod:`monsterpp.io.ros`).
"""
