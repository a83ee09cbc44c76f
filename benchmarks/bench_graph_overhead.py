"""Per-call overhead of a graph runtime's predictor: what a :class:`monsterpp.Predictor` call adds around its
stage graphs (reading the views, padding, the hand-over to the graphs and back, cropping), against the same
stage graphs run alone on arrays padded once, in the same process, interleaved call by call.

    python benchmarks/bench_graph_overhead.py [--runtime openvino|onnxruntime] [--size 256x512] [--calls 20]
        [--threads 2]

The model is the shipped default at its default iterations, on a generated pair (no benchmark image). Printed:
the median time of a predictor call and of the graphs alone, their difference (the overhead, ms) and their
ratio. Run it on two checkouts in turn (``PYTHONPATH=OTHER/src``) to compare their overheads.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _args import size_arg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runtime", default="openvino", choices=("openvino", "onnxruntime"))
    ap.add_argument("--size", type=size_arg, default=(256, 512), help="HxW of the pair (default 256x512)")
    ap.add_argument("--calls", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import monsterpp

    h, w = args.size
    predictor = monsterpp.Predictor("default", runtime=args.runtime, threads=args.threads).prepare(h, w)
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    right = np.roll(left, -8, axis=1)
    pad_h, pad_w = (-h) % 32, (-w) % 32
    shape = (h + pad_h, w + pad_w)
    graphs = predictor.stages.stage_graphs(shape, getattr(predictor.model, "supports_confidence", False), False)

    def padded(img: np.ndarray) -> np.ndarray:
        a = img.transpose(2, 0, 1)[None].astype(np.float32)
        return np.pad(a, ((0, 0), (0, 0), (pad_h // 2, pad_h - pad_h // 2), (pad_w // 2, pad_w - pad_w // 2)),
                      mode="edge")

    feeds = {"left": padded(left), "right": padded(right)}
    kinds = graphs.kinds(None)

    def bare() -> None:
        state = graphs.begin(dict(feeds))
        for kind in kinds:
            graphs.step(state, kind)
        graphs.finish(state)

    call_t, bare_t = [], []
    for _ in range(args.calls):
        t0 = time.perf_counter()
        predictor(left, right)
        t1 = time.perf_counter()
        bare()
        t2 = time.perf_counter()
        call_t.append(t1 - t0)
        bare_t.append(t2 - t1)
    call_ms, bare_ms = 1000 * float(np.median(call_t)), 1000 * float(np.median(bare_t))
    print(f"{args.runtime} {h}x{w}, default model, {len(kinds)} iterations, {args.threads} threads, "
          f"{args.calls} calls: predictor call {call_ms:.1f} ms, graphs alone {bare_ms:.1f} ms, "
          f"overhead {call_ms - bare_ms:+.1f} ms, ratio {call_ms / bare_ms:.3f}")


if __name__ == "__main__":
    main()
