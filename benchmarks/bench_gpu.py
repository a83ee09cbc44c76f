"""GPU latency and peak memory of MonSter++ and RT-MonSter++, float32 vs bf16 (and fp16) autocast.

For each model and size (default 384x1248 and 773x2560, HxW) and each precision it prints the median
latency over ``--repeats`` timed runs after ``--warmup`` untimed ones (CUDA events, so no host sync
inside the forward is needed), ``torch.cuda.max_memory_allocated`` of that configuration, and the
disparity difference of each reduced precision against float32 (mean / max px). Weights follow the
parity tests' deterministic rule; the input is a random-texture pair shifted by 8 px. ``--compile``
wraps the model in ``torch.compile`` first. ``--tensorrt`` also builds fp16 TensorRT engines: RT-MonSter++'s
one graph, and MonSter++'s stage graphs (``monsterpp export --staged``) looped at ``--iters``
(:func:`bench_runtimes._tensorrt`).

    python benchmarks/bench_gpu.py [--sizes 384x1248,773x2560] [--precisions fp32,bf16,fp16]
                                   [--models monster,rt] [--iters 32] [--repeats 5] [--compile] [--tensorrt]

No GPU figures have been measured with it (the development machines have no GPU); ``--device cpu``
with a small ``--sizes`` smoke-tests it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {"monster": "monster_vits", "rt": "rt_vits"}
DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16}


def _sizes(text: str):
    out = []
    for part in text.split(","):
        h, w = (int(v) for v in part.lower().split("x"))
        out.append((h, w))
    return out


def _pad32(x: torch.Tensor) -> torch.Tensor:
    h, w = x.shape[-2:]
    return torch.nn.functional.pad(x, (0, (-w) % 32, 0, (-h) % 32), mode="replicate")


def run_one(model, left, right, iters, precision, device, warmup, repeats):
    ctx = (torch.autocast(device.type, dtype=DTYPES[precision]) if precision != "fp32"
           else torch.autocast(device.type, enabled=False))
    cuda = device.type == "cuda"
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    times = []
    with torch.inference_mode(), ctx:
        for i in range(warmup + repeats):
            if cuda:
                start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
                start.record()
                out = model(left, right, iters=iters)
                end.record()
                torch.cuda.synchronize()
                ms = start.elapsed_time(end)
            else:
                import time
                t = time.perf_counter()
                out = model(left, right, iters=iters)
                ms = (time.perf_counter() - t) * 1e3
            if i >= warmup:
                times.append(ms)
    peak = torch.cuda.max_memory_allocated() / 2**20 if cuda else float("nan")
    return statistics.median(times), peak, out.float()[..., : left.shape[-2], : left.shape[-1]].cpu().numpy()


def main(argv=None) -> int:
    from monsterpp.testing import parity_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=_sizes, default=_sizes("384x1248,773x2560"))
    ap.add_argument("--precisions", default="fp32,bf16,fp16")
    ap.add_argument("--models", default="monster,rt")
    ap.add_argument("--iters", type=int, default=32)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--compile", action="store_true", help="torch.compile the model first")
    ap.add_argument("--tensorrt", action="store_true", help="also fp16 TensorRT engines (the stage graphs' loop)")
    args = ap.parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        ap.error("no CUDA device; use --device cpu for a smoke test")
    precisions = args.precisions.split(",")
    if "fp32" not in precisions:
        precisions.insert(0, "fp32")
    name = torch.cuda.get_device_name() if device.type == "cuda" else "cpu"
    print(f"bench_gpu on {name}, batch {args.batch}, compile={args.compile}", flush=True)
    for key in args.models.split(","):
        model = parity_model(LAYOUTS[key], 0).to(device)
        if args.compile:
            model = torch.compile(model)
        iters = args.iters if key == "monster" else 4
        for h, w in args.sizes:
            g = torch.Generator().manual_seed(0)
            left = (torch.rand(args.batch, 3, h, w, generator=g) * 255)
            right = torch.roll(left, -8, -1)
            left, right = _pad32(left).to(device), _pad32(right).to(device)
            ref = None
            for precision in precisions:
                try:
                    ms, peak, disp = run_one(model, left, right, iters, precision, device, args.warmup, args.repeats)
                except torch.cuda.OutOfMemoryError:
                    print(f"  {key:8s} {h}x{w} {precision}: out of memory", flush=True)
                    continue
                line = f"  {key:8s} {h}x{w} {precision:5s} latency {ms:9.1f} ms  peak {peak:9.0f} MiB"
                if precision == "fp32":
                    ref = disp
                elif ref is not None:
                    d = np.abs(disp - ref)
                    line += f"  vs fp32: mean {d.mean():.4f} px, max {d.max():.4f} px"
                print(line, flush=True)
    if args.tensorrt:
        _tensorrt_rows(args)
    return 0


def _tensorrt_rows(args) -> None:
    """TensorRT fp16 engines of the same models at each size (bench_runtimes' engine runner)."""
    import tempfile

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_runtimes import _tensorrt
    from monsterpp.export import export_onnx
    from monsterpp.export.staged import export_stages
    from monsterpp.testing import parity_model

    tmp = Path(tempfile.mkdtemp(prefix="bench_gpu_trt_"))
    for h, w in args.sizes:
        ph, pw = -(-h // 32) * 32, -(-w // 32) * 32
        if "rt" in args.models:
            onnx_path = tmp / f"rt_{ph}x{pw}.onnx"
            export_onnx(parity_model("rt_vits", 0), onnx_path, ph, pw)
            print(f"  rt       {h}x{w} TensorRT {_tensorrt(str(onnx_path), (ph, pw), args.repeats)}", flush=True)
        if "monster" in args.models:
            stages = tmp / f"monster_{ph}x{pw}"
            export_stages(parity_model("monster_vits", 0), stages, ph, pw)
            said = _tensorrt("", (ph, pw), args.repeats, str(stages), [args.iters])
            print(f"  monster  {h}x{w} TensorRT {said}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
