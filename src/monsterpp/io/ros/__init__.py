"""ROS bags and messages: the bag reader (:mod:`~monsterpp.io.ros.bags`) and writer
(:mod:`~monsterpp.io.ros.bag_writer`), images, ``camera_info`` and the output messages
(:mod:`~monsterpp.io.ros.messages`), with ``rosbags`` or ``rclpy``'s classes (imports: io, core).
"""
