"""Run by tests/ros2/test_node_limits.py: a camera driver as most are run, in a process without this package's
Fast DDS profile, publishing 640x480 rgb8 pairs best effort (sensor-data QoS) at 15 Hz, with their camera_info,
under ``/stereo``, for ``argv[1]`` seconds."""

import sys
import time

import numpy as np


def main() -> None:
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image

    seconds = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("plain_camera")
    h, w = 480, 640
    pubs = {side: node.create_publisher(Image, f"/stereo/{side}/image_rect", qos_profile_sensor_data)
            for side in ("left", "right")}
    infos = {side: node.create_publisher(CameraInfo, f"/stereo/{side}/camera_info", qos_profile_sensor_data)
             for side in ("left", "right")}
    data = np.random.default_rng(0).integers(0, 256, h * w * 3, dtype=np.uint8).tobytes()
    start, k = time.monotonic(), 0
    while time.monotonic() - start < seconds:
        stamp = time.time_ns()
        for side, tx in (("left", 0.0), ("right", -60.0 * 0.12)):
            img = Image(height=h, width=w, encoding="rgb8", step=3 * w, data=data)
            info = CameraInfo(height=h, width=w, k=[60.0, 0, w / 2, 0, 60.0, h / 2, 0, 0, 1],
                              p=[60.0, 0, w / 2, tx, 0, 60.0, h / 2, 0, 0, 0, 1, 0], r=[1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                              d=[0.0] * 5, distortion_model="plumb_bob")
            for msg in (img, info):
                msg.header.stamp.sec, msg.header.stamp.nanosec = stamp // 10**9, stamp % 10**9
                msg.header.frame_id = "cam"
            pubs[side].publish(img)
            infos[side].publish(info)
        k += 1
        time.sleep(max(0.0, start + k / 15 - time.monotonic()))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
