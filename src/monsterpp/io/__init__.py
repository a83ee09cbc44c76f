"""Files in and out: image and disparity formats, encodings of the datasets' ground truth, EXR, point clouds,
video files, calibration files, colour maps, disparity to depth and points; :mod:`monsterpp.io.ros`: ROS bags
and messages (imports: core).
"""
