"""ROS bags and messages: the bag reader and writer, images, ``camera_info``, the output messages.

The reader is :mod:`~monsterpp.io.ros.bags`, the writer :mod:`~monsterpp.io.ros.bag_writer`, the messages (with
``rosbags``' or ``rclpy``'s classes) :mod:`~monsterpp.io.ros.messages`.
"""
