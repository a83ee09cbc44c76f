"""Where a stream's wall time goes (reading and decoding, the network, encoding and writing) for a folder of
pairs and a ROS bag, and what overlapping the I/O with the network gains.

Inputs are generated (``render_rich_pair``, seeds 8_000_000+; never a benchmark image): ``--pairs`` pairs at
``--size`` as PNG files in two folders, and the same pairs as ``sensor_msgs/Image`` rgb8 messages with
``camera_info`` in a ROS 2 bag. Each source runs three ways with one predictor (``--weights``, eager PyTorch
unless ``--runtime``), confidence, depth and point clouds on:

* ``network only``: the frame processor on frames already decoded in memory, no sink (the ceiling);
* ``serial``: :class:`monsterpp.Stream` reading, computing and writing one after the other, with the share of
  each in its wall time;
* ``overlap``: the same with ``overlap=True`` (a reading and a writing thread beside the network).

Printed: pairs/s of each, and each one's ratio to the network-only ceiling measured in the same run::

    python benchmarks/bench_stream.py [--pairs 64] [--size 480x640] [--weights default] [--runtime torch]
        [--threads 2] [--iters N] [--sources folder,bag]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time


from _args import size_arg


def _scenes(n: int, h: int, w: int):
    from monsterpp.data.scenes import render_rich_pair

    for i in range(n):
        r = render_rich_pair(h, w, seed=8_000_000 + i, layout=("floating", "ground", "room")[i % 3],
                             max_disp=float(min(120, w / 4)))
        yield r["left"], r["right"]


def _inputs(root: str, n: int, h: int, w: int):
    from monsterpp.io.formats import write_image
    from monsterpp.testing.bags import stereo_sequence_bag

    os.makedirs(os.path.join(root, "left"))
    os.makedirs(os.path.join(root, "right"))
    frames = list(_scenes(n, h, w))
    for k, (left, right) in enumerate(frames):
        write_image(os.path.join(root, "left", f"{k:04d}.png"), left)
        write_image(os.path.join(root, "right", f"{k:04d}.png"), right)
    bag, _ = stereo_sequence_bag(os.path.join(root, "drive"), "ros2", frames=frames, fx=500.0, baseline=0.1,
                                 cx=w / 2, cy=h / 2, doffs=0.0)
    return bag


def _source(kind: str, root: str, bag_path: str):
    from monsterpp.io.inputs import pair_inputs
    from monsterpp.io.ros.bags import StereoBag
    from monsterpp.stream import BagFrames, PairFiles

    if kind == "folder":
        return PairFiles(pair_inputs(os.path.join(root, "left"), os.path.join(root, "right")))
    bag = StereoBag.open(bag_path, "/cam/left/image_raw", "/cam/right/image_raw")
    return BagFrames(bag, bag.pairs)


def _sinks(kind: str, stream, out: str, source):
    from monsterpp.stream import BagSink, FileSink

    if kind == "folder":
        return [FileSink(out, stream.options, stream.geometry)]
    return [BagSink(out + ".bag", source.bag.kind, points=True, confidence=True,
                    max_disp=stream.processor.max_disp)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", type=int, default=64)
    p.add_argument("--size", type=size_arg, default=(480, 640))
    p.add_argument("--weights", default="default")
    p.add_argument("--runtime", default="torch")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--iters", type=int, default=None)
    p.add_argument("--sources", default="folder,bag")
    args = p.parse_args()

    import torch

    import monsterpp
    from monsterpp.stream import ExtraOptions, Stream, resolve_geometry

    if args.threads:
        torch.set_num_threads(args.threads)
    h, w = args.size
    root = tempfile.mkdtemp(prefix="monsterpp-bench-stream-")
    try:
        bag_path = _inputs(root, args.pairs, h, w)
        kw = {} if args.runtime == "torch" else {"threads": args.threads}
        predictor = monsterpp.Predictor(args.weights, runtime=args.runtime, iters=args.iters, **kw)
        predictor.prepare(h, w, confidence=True)
        print(f"{args.pairs} pairs {h}x{w}, {args.weights} on {args.runtime}, torch threads {torch.get_num_threads()}; "
              "confidence, depth and point clouds on")
        print(f"{'source':8} {'run':14} {'pairs/s':>8} {'x ceiling':>9}  {'read':>6} {'network':>8} {'write':>6}")
        for kind in args.sources.split(","):
            options = ExtraOptions(confidence=True) if kind == "bag" else \
                ExtraOptions(confidence=True, focal=500.0, baseline=0.1)
            source = _source(kind, root, bag_path)
            geometry = resolve_geometry(options, source.geometry)
            frames = [f.load() for f in source]
            ceiling_stream = Stream(frames, predictor, options=options, geometry=geometry)
            t0 = time.perf_counter()
            n = sum(1 for _ in ceiling_stream)
            ceiling = n / (time.perf_counter() - t0)
            print(f"{kind:8} {'network only':14} {ceiling:8.3f} {1.0:9.2f}")
            for overlap in (False, True):
                out = os.path.join(root, f"out-{kind}-{overlap}")
                source = _source(kind, root, bag_path)
                stream = Stream(source, predictor, options=options, overlap=overlap)
                stream.sinks = _sinks(kind, stream, out, source)
                report = stream.run()
                rate = report.done / report.seconds
                shares = [100 * v / report.seconds for v in (report.reading, report.network, report.writing)]
                name = "overlap" if overlap else "serial"
                print(f"{kind:8} {name:14} {rate:8.3f} {rate / ceiling:9.2f}  " +
                      " ".join(f"{s:5.1f}%" if i != 1 else f"{s:7.1f}%" for i, s in enumerate(shares)))
        print("read/network/write: shares of the run's wall time (with overlap they run at once and add up past "
              "100 %)")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
