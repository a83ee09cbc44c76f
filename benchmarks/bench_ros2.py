"""The ROS 2 node against its network: ``monsterpp ros2``'s output rate and latency next to the network-only
rate of the same predictor, measured in one run.

For each model (the shipped default, ``monsterpp_tiny``; RT-MonSter++ ViT-S with weights of the official
layout from the parity rule, saved as an official ``.pth``) and each configuration (eager torch fp32, OpenVINO
f32 and int8, and OpenVINO bf16 where the CPU has AMX or AVX-512 BF16):

1. **network only**: a :class:`monsterpp.Predictor` of the configuration, prepared for the size as the node
   prepares it, called on ``--pairs`` generated pairs (each starting from the previous disparity, as the
   node does after its first pair): seconds per pair and its rate.
2. **node**: ``monsterpp ros2`` with the same weights, runtime, precision and threads as a subprocess; this
   process publishes stereo pairs (rgb8, with camera_info, stamped when sent) at ``--camera-rate`` Hz, faster
   than the network, and receives ``disparity`` and ``depth``: the output rate over ``--outputs`` outputs after
   the first, and the latency from a pair's stamp to its disparity's arrival here.

Printed per row: network s/pair and pairs/s, node pairs/s and its ratio to the network's (target >= 0.90),
latency and its ratio to the network time (target <= 1.5). The graph runtimes export, convert and quantise
into a cache folder of this run first (the network-only step), and the node loads them from there.

    python benchmarks/bench_ros2.py [--size 480x640] [--models default,rt] [--configs torch:fp32,openvino:fp32,openvino:int8]
        [--pairs 6] [--outputs 8] [--camera-rate 15] [--threads 2]

Needs the ros2, ros and deploy extras. Nothing else should run on the machine meanwhile.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Tuple

import numpy as np

from _args import size_arg

DEFAULT_CONFIGS = ("torch:fp32", "openvino:fp32", "openvino:int8")


def _has_fast_bf16() -> bool:
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def _weights(model: str, root: str) -> str:
    if model == "default":
        return "default"
    import torch

    from monsterpp.testing import official_layout, seeded_state_dict

    path = os.path.join(root, "rt_monster_vits.pth")
    torch.save(seeded_state_dict(official_layout("rt_vits"), 0), path)
    return path


def _frames(n: int, h: int, w: int) -> List[Tuple[np.ndarray, np.ndarray]]:
    from monsterpp.testing.layouts import stereo_pair

    return [stereo_pair(h, w, 8 + k % 5, seed=k) for k in range(n)]


def _network_only(weights: str, runtime: str, precision: str, threads: int, frames) -> float:
    """Mean seconds per pair of the predictor alone, prepared as the node prepares it (the first pair's
    graphs and the warm-started ones), each pair starting from the previous disparity (the node's steady
    state; the first, cold pair is not timed)."""
    import monsterpp

    h, w = frames[0][0].shape[:2]
    predictor = monsterpp.Predictor(weights, runtime=runtime, precision=precision, threads=threads)
    try:
        predictor.prepare(h, w, warm_start=False)
        predictor.prepare(h, w, warm_start=True)
        prev = predictor(*frames[-1]).disparity
        t0 = time.perf_counter()
        for left, right in frames:
            prev = predictor(left, right, init_disp=prev).disparity
        return (time.perf_counter() - t0) / len(frames)
    finally:
        predictor.close()


class _Camera:
    """Publishes the frames round and round at ``rate`` Hz, stamped when sent; records the disparity arrivals."""

    def __init__(self, domain: int, frames, rate: float) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from monsterpp.ros2.publish import message_class
        from monsterpp.testing.bags import camera_info_message, image_message, typestore

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_camera", context=self.context)
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
        img, info = message_class("sensor_msgs/msg/Image"), message_class("sensor_msgs/msg/CameraInfo")
        self.pubs = {k: self.node.create_publisher(t, f"/bench/{k}", qos) for k, t in
                     (("left/image_rect", img), ("right/image_rect", img), ("left/camera_info", info),
                      ("right/camera_info", info))}
        self.arrivals: List[Tuple[float, int]] = []  # (receive time ns, stamp ns)
        self.node.create_subscription(message_class("stereo_msgs/msg/DisparityImage"), "/bench/disparity",
                                      self._got, QoSProfile(depth=10))
        self.ts, self.frames, self.rate = typestore("ros2"), frames, rate
        self.image_message, self.info_message = image_message, camera_info_message
        self._stop = threading.Event()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.threads = [threading.Thread(target=self.executor.spin, daemon=True),
                        threading.Thread(target=self._publish, daemon=True)]
        for t in self.threads:
            t.start()

    def _got(self, msg: Any) -> None:
        s = msg.header.stamp
        self.arrivals.append((time.time_ns(), int(s.sec) * 1_000_000_000 + int(s.nanosec)))

    def _messages(self) -> List[List[Tuple[str, bytearray]]]:
        """Each frame's four messages, serialised once (CDR: the stamp is the 8 bytes after the 4-byte
        encapsulation header, and is written in place when sent), so that the camera costs what a driver
        does, not what building messages in Python does."""
        h, w = self.frames[0][0].shape[:2]
        out = []
        for left, right in self.frames:
            msgs = []
            for key, tx in (("left/camera_info", 0.0), ("right/camera_info", -500.0 * 0.1)):
                m = self.info_message("ros2", 0, "cam", w, h, fx=500.0, cx=(w - 1) / 2, cy=(h - 1) / 2, tx=tx)
                msgs.append((key, bytearray(self.ts.serialize_cdr(m[1], m[0]).tobytes())))
            for key, view in (("left/image_rect", left), ("right/image_rect", right)):
                m = self.image_message("ros2", 0, "cam", view, "rgb8")
                msgs.append((key, bytearray(self.ts.serialize_cdr(m[1], m[0]).tobytes())))
            out.append(msgs)
        return out

    def _publish(self) -> None:
        import struct

        frames = self._messages()
        k, due = 0, time.perf_counter()
        while not self._stop.is_set():
            stamp = time.time_ns()
            for key, data in frames[k % len(frames)]:
                struct.pack_into("<iI", data, 4, stamp // 1_000_000_000, stamp % 1_000_000_000)
                self.pubs[key].publish(bytes(data))
            k += 1
            due += 1.0 / self.rate
            self._stop.wait(max(0.0, due - time.perf_counter()))

    def close(self) -> None:
        self._stop.set()
        self.threads[1].join(10)  # the publisher, before its node goes
        self.executor.shutdown(timeout_sec=5)
        self.node.destroy_node()
        self.context.try_shutdown()


def _node_run(weights: str, runtime: str, precision: str, threads: int, frames, rate: float, outputs: int,
              env: Dict[str, str], domain: int, log_path: str) -> Tuple[float, float]:
    """The node's output rate (pairs/s) and mean latency (s) over ``outputs`` outputs after the first."""
    h, w = frames[0][0].shape[:2]
    cmd = [sys.executable, "-m", "monsterpp", "ros2", "--weights", weights, "--runtime", runtime, "--precision",
           precision, "--threads", str(threads), "--width", str(w), "--height", str(h), "--log-period",
           os.environ.get("BENCH_ROS2_LOG_PERIOD", "0"),
           "--ros-args", "-r", "__ns:=/bench"]
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    camera = None
    try:
        camera = _Camera(domain, frames, rate)
        deadline = time.monotonic() + 900
        while len(camera.arrivals) < outputs + 2:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the node gave {len(camera.arrivals)} outputs; its log: {open(log_path).read()}")
            time.sleep(0.05)
        got = camera.arrivals[2:outputs + 2]  # the first: after preparing; the second: may have waited for it
    finally:
        if camera is not None:
            camera.close()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
    times = [t for t, _ in got]
    rate_out = (len(times) - 1) / ((times[-1] - times[0]) / 1e9)
    latency = float(np.mean([(t - s) / 1e9 for t, s in got]))
    return rate_out, latency


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=size_arg, default=(480, 640))
    p.add_argument("--models", default="default,rt")
    p.add_argument("--configs", default=None, help=f"default: {','.join(DEFAULT_CONFIGS)} (+ openvino:bf16 where "
                                                   "the CPU has AMX or AVX-512 BF16)")
    p.add_argument("--pairs", type=int, default=6)
    p.add_argument("--outputs", type=int, default=8)
    p.add_argument("--camera-rate", type=float, default=15.0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--keep-logs", metavar="DIR", help="copy the nodes' logs (with their status lines) here")
    p.add_argument("--log-period", type=float, default=0.0, help="the nodes' status line period (0: none)")
    args = p.parse_args()
    configs = args.configs.split(",") if args.configs else list(DEFAULT_CONFIGS) + (
        ["openvino:bf16"] if _has_fast_bf16() else [])

    from monsterpp.ros2 import DDS_PROFILE

    root = tempfile.mkdtemp(prefix="monsterpp-bench-ros2-")
    os.environ["MONSTERPP_CACHE"] = os.path.join(root, "cache")  # the network-only step fills it, the node reads it
    domain = 90 + os.getpid() % 10
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", FASTDDS_DEFAULT_PROFILES_FILE=DDS_PROFILE,
                      ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=os.path.join(root, "ros-log"))
    env = dict(os.environ)
    os.environ["BENCH_ROS2_LOG_PERIOD"] = str(args.log_period)
    h, w = args.size
    frames = _frames(args.pairs, h, w)
    print(f"{h}x{w}, {args.threads} threads; camera {args.camera_rate:g} Hz (rgb8 + camera_info, best effort); "
          f"network: {args.pairs} pairs after prepare; node: {args.outputs} outputs after the first two")
    print(f"{'model':8} {'config':14} {'net s':>7} {'net /s':>7} {'node /s':>8} {'ratio':>6} {'latency':>8} "
          f"{'x net':>6}")
    try:
        for model in args.models.split(","):
            weights = _weights(model, root)
            for config in configs:
                runtime, _, precision = config.partition(":")
                net = _network_only(weights, runtime, precision, args.threads, frames)
                log_path = os.path.join(root, f"node-{model}-{runtime}-{precision}.log")
                rate, latency = _node_run(weights, runtime, precision, args.threads, frames, args.camera_rate,
                                          args.outputs, env, domain, log_path)
                print(f"{model:8} {config:14} {net:7.3f} {1 / net:7.3f} {rate:8.3f} {rate * net:6.2f} "
                      f"{latency:8.3f} {latency / net:6.2f}", flush=True)
    finally:
        if args.keep_logs:
            os.makedirs(args.keep_logs, exist_ok=True)
            for name in os.listdir(root):
                if name.endswith(".log"):
                    shutil.copy(os.path.join(root, name), args.keep_logs)
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
