"""RT-MonSter++: PyTorch eager vs onnxruntime (CPU) latency at one resolution.

Exports the model (random weights; latency does not depend on them) to a temporary ONNX file,
then times both runtimes on the same input in this process and prints the ratio.

    python benchmarks/bench_onnx.py [--height 384 --width 1248 --repeats 3 --threads N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import monsterpp
from monsterpp.export import export_onnx


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=1248)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args(argv)
    import onnxruntime as ort

    if a.threads:
        torch.set_num_threads(a.threads)
    threads = torch.get_num_threads()
    model = monsterpp.create_model("rt_monsterpp").eval()
    g = torch.Generator().manual_seed(0)
    left = torch.rand(1, 3, a.height, a.width, generator=g) * 255
    right = torch.roll(left, shifts=-8, dims=-1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rt.onnx"
        t = time.perf_counter()
        export_onnx(model, path, a.height, a.width)
        export_s = time.perf_counter() - t
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        feed = {"left": left.numpy(), "right": right.numpy()}

        def run_ort():
            return sess.run(["disparity"], feed)[0]

        def run_torch():
            with torch.inference_mode():
                return model(left, right).numpy()

        results = {}
        for name, fn in (("pytorch", run_torch), ("onnxruntime", run_ort)):
            out = fn()  # warm-up
            times = []
            for _ in range(a.repeats):
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            results[name] = (min(times), out)
    diff = np.abs(results["pytorch"][1] - results["onnxruntime"][1])
    base = results["pytorch"][0]
    print(f"RT-MonSter++ {a.height}x{a.width}, CPU, {threads} threads (export took {export_s:.0f} s)")
    for name, (sec, _) in results.items():
        print(f"  {name:12s} {sec * 1000:9.1f} ms   ratio vs pytorch {sec / base:.3f}")
    print(f"  output agreement: mean |diff| {diff.mean():.2e} px, max {diff.max():.2e} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
