"""Every runtime and precision on this machine: speed, peak memory and accuracy as ratios to eager float32.

For each model (RT-MonSter++ ViT-S and MonSter++ ViT-S, weights of the official layouts from the parity rule,
:func:`monsterpp.testing.parity_model`; ``--models default``: the shipped default model) at one size (default
384x1248) on N threads (default 2), each configuration runs in its own subprocess, so that its peak resident
memory (``ru_maxrss``) is its own: ``torch`` fp32 (the baseline of every ratio) and bf16, ``torch+compile``
(``torch.compile``, inductor), ``onnxruntime`` fp32 and ``openvino`` fp32, bf16 and int8. The graph runtimes
run MonSter++ as its stage graphs (fp32, bf16 and int8, each stage graph calibrated on its own states),
``openvino+unrolled`` as the one graph with every iteration unrolled, for comparison. A graph runtime's graph
is exported (and converted, quantised) into the cache by a preparation subprocess first, so that the timed
process only loads it, as a later run of ``monsterpp predict --runtime ...`` does. Printed per configuration:
wall time (best of ``--repeats``), peak RSS, mean/max |diff| of the disparity against eager float32 on the
same random-texture pair, and every ratio against eager float32 of the same run.

Then the accuracy with the shipped default model (``monsterpp_tiny``) on held-out generated scenes
(``render_rich_pair``, seeds 7_000_000+, as ``benchmarks/bench_default_model.py``; int8 calibrates on
other seeds, :mod:`monsterpp.runtimes.quantize`): EPE against the ground truth and its ratio to eager
float32, and the mean |diff| to eager float32.

TensorRT (``--tensorrt``): fp16 engines built with the ``tensorrt`` package from the same ONNX graphs, timed
on a CUDA GPU: RT-MonSter++'s one graph, and MonSter++'s stage graphs run as a loop at each ``--iters``
(``monsterpp export --staged``'s graphs); it says "unrun" where there is no GPU or no ``tensorrt``.

    python benchmarks/bench_runtimes.py [--size 384x1248] [--models rt,monster,default] [--iters 8,32]
        [--configs torch:fp32,torch:bf16,torch+compile:fp32,onnxruntime:fp32,openvino:fp32,openvino:bf16,openvino:int8]
        [--repeats 3] [--threads 2] [--accuracy-pairs 8] [--accuracy-size 320x576] [--cache-dir DIR] [--tensorrt]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from _args import size_arg

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {"monster": "monster_vits", "rt": "rt_vits", "default": None}
ALL_CONFIGS = ("torch:fp32", "torch:bf16", "torch+compile:fp32", "onnxruntime:fp32", "openvino:fp32",
               "openvino+unrolled:fp32", "openvino:bf16", "openvino:int8")

_CHILD = r"""
import json, logging, os, resource, sys, time
import numpy as np, torch
a = json.loads(sys.argv[1])
torch.set_num_threads(a["threads"])
import monsterpp
from monsterpp.inference import predict
from monsterpp.runtimes import make_runtime
from monsterpp.testing import parity_model
name, _, variant = a["runtime"].partition("+")
compile_ = variant == "compile"
if a["model"] == "default":
    model = monsterpp.load_model("default")
else:
    model = parity_model(a["layout"], 0)
options = {"threads": a["threads"]}
if name != "torch":
    options.update(cache_dir=a["cache_dir"], calibration_pairs=a["calibration_pairs"], staged=variant != "unrolled")
runtime = make_runtime(name, **options)
if compile_:  # the lean path's direct oneDNN 3-D convolutions do not trace under fake tensors: the plain path
    model.set_inference_options(lean_inference=False)
    model.forward = torch.compile(model.forward, dynamic=False)
kw = dict(iters=a["iters"], precision=a["precision"], runtime=runtime)
out, walls, first = {}, [], None
if a["pairs"]:  # accuracy: generated scenes with ground truth
    from monsterpp.data.scenes import render_rich_pair
    h, w = a["size"]
    epe, disps = [], []
    for i in range(a["pairs"]):
        seed = 7_000_000 + 1000 * (i % 3) + i // 3
        r = render_rich_pair(h, w, seed=seed, layout=("floating", "ground", "room")[i % 3],
                             max_disp=float(np.random.default_rng(seed).uniform(24, min(200, w / 3))))
        d = predict(model, r["left"], r["right"], **kw)
        epe.append(float(np.abs(d - r["disp"])[r["valid"]].mean()))
        disps.append(d)
    np.save(a["out"], np.stack(disps))
    out["epe"] = float(np.mean(epe))
else:
    h, w = a["size"]
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    right = np.roll(left, -8, axis=1)
    t = time.perf_counter()
    disp = predict(model, left, right, **kw)  # the first call opens the cached graph, or compiles: not timed
    first = time.perf_counter() - t
    for _ in range(0 if a["prepare"] else a["repeats"]):
        t = time.perf_counter()
        disp = predict(model, left, right, **kw)
        walls.append(time.perf_counter() - t)
    np.save(a["out"], disp)
    out.update(wall_s=min(walls) if walls else None, first_s=first)
out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def _child(**kw) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(kw["threads"]), PYTHONPATH=str(ROOT / "src"))
    res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(kw)], capture_output=True, text=True, env=env)
    if res.returncode != 0:
        return {"error": (res.stderr.strip().splitlines() or ["failed"])[-1][:200]}
    return json.loads(res.stdout.strip().splitlines()[-1])


def _trt_engine(trt, logger, onnx_path: str):
    builder = trt.Builder(logger)
    network = builder.create_network(0)
    parser = trt.OnnxParser(network, logger)
    if not parser.parse_from_file(onnx_path):
        raise RuntimeError("; ".join(str(parser.get_error(i)) for i in range(parser.num_errors))[:300])
    config = builder.create_builder_config()
    config.set_flag(trt.BuilderFlag.FP16)
    engine = trt.Runtime(logger).deserialize_cuda_engine(builder.build_serialized_network(network, config))
    return engine, engine.create_execution_context()


def _trt_run(trt, engine, context, tensors: dict, stream) -> dict:
    """One engine run on CUDA tensors by name (the inputs from ``tensors``; new outputs returned)."""
    import torch

    out = {}
    for i in range(engine.num_io_tensors):
        name = engine.get_tensor_name(i)
        if engine.get_tensor_mode(name) == trt.TensorIOMode.INPUT:
            context.set_tensor_address(name, tensors[name].data_ptr())
        else:
            out[name] = torch.empty(tuple(engine.get_tensor_shape(name)), device="cuda")
            context.set_tensor_address(name, out[name].data_ptr())
    context.execute_async_v3(stream.cuda_stream)
    return out


def _tensorrt(onnx_path: str, size, repeats: int, staged_dir: str = None, iters=()) -> str:
    """Time fp16 TensorRT engines of ``onnx_path`` (one graph), or of the stage graphs in ``staged_dir`` looped
    over each of ``iters``, on the GPU; or say why it is unrun."""
    try:
        import tensorrt as trt  # noqa: F401
        import torch
    except ImportError as e:
        return f"unrun (no {e.name} package)"
    if not torch.cuda.is_available():
        return "unrun (no CUDA GPU)"
    import time

    logger = trt.Logger(trt.Logger.WARNING)
    h, w = size
    left = torch.rand(1, 3, h, w, device="cuda") * 255
    feeds = {"left": left, "right": torch.roll(left, -8, -1)}
    stream = torch.cuda.Stream()
    try:
        if staged_dir is None:
            engine, context = _trt_engine(trt, logger, onnx_path)
            runs = {"one graph": lambda: _trt_run(trt, engine, context, feeds, stream)}
        else:
            from monsterpp.runtimes.staged import OUTPUT_PREFIX, read_stages, step_kinds

            manifest = read_stages(staged_dir)
            engines = {g: _trt_engine(trt, logger, str(Path(staged_dir) / spec["file"]))
                       for g, spec in manifest["graphs"].items()}

            def loop(n):
                state = dict(feeds)
                steps = [g for k in step_kinds(manifest["schedule"], n) for g in manifest["steps"][k]]
                for graph in ["begin"] + steps + ["finish"]:
                    out = _trt_run(trt, *engines[graph], state, stream)
                    state.update({k[len(OUTPUT_PREFIX):]: v for k, v in out.items()})
                return state

            runs = {f"stages, {n} iters": (lambda n=n: loop(n)) for n in iters}
    except RuntimeError as e:
        return f"failed: {e}"
    said = []
    for label, run in runs.items():
        times = []
        for _ in range(repeats + 1):
            torch.cuda.synchronize()
            t = time.perf_counter()
            run()
            stream.synchronize()
            times.append(time.perf_counter() - t)
        said.append(f"{label}: {min(times[1:]) * 1000:.1f} ms")
    return f"fp16 engines on {torch.cuda.get_device_name()}: " + ", ".join(said)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=size_arg, default=(384, 1248), help="HxW of the speed runs (default 384x1248)")
    ap.add_argument("--models", default="rt,monster", help="rt (RT-MonSter++ ViT-S), monster (MonSter++ ViT-S), "
                    "default (the shipped default model)")
    ap.add_argument("--iters", default="8,32", help="MonSter++ iterations, comma-separated (RT: its 4)")
    ap.add_argument("--configs", default=",".join(ALL_CONFIGS), help="runtime:precision list")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per configuration (best is reported)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--accuracy-pairs", type=int, default=8, help="generated scenes for the accuracy table (0: none)")
    ap.add_argument("--accuracy-size", type=size_arg, default=(320, 576))
    ap.add_argument("--calibration-pairs", type=int, default=12, help="int8: generated calibration pairs")
    ap.add_argument("--cache-dir", help="export cache (default: a new temporary folder: every export is timed)")
    ap.add_argument("--tensorrt", action="store_true", help="also the TensorRT fp16 engine (needs a CUDA GPU)")
    args = ap.parse_args(argv)
    configs = [c for c in args.configs.split(",") if c]
    bad = [c for c in configs if c not in ALL_CONFIGS] + [m for m in args.models.split(",") if m and m not in LAYOUTS]
    if bad:
        ap.error(f"unknown configuration or model: {', '.join(bad)} (configurations: {', '.join(ALL_CONFIGS)})")
    if "torch:fp32" not in configs:
        configs.insert(0, "torch:fp32")  # the baseline of every ratio
    cache = args.cache_dir or tempfile.mkdtemp(prefix="bench_runtimes_")
    tmp = Path(tempfile.mkdtemp(prefix="bench_runtimes_out_"))
    h, w = args.size
    cpu = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    flags = [f for f in ("avx2", "avx512f", "avx512_bf16", "avx512_vnni", "avx_vnni", "amx_bf16", "amx_int8")
             if f" {f}" in cpu]
    print(f"bench_runtimes: {h}x{w}, {args.threads} threads, best of {args.repeats}; CPU flags: {' '.join(flags)}",
          flush=True)
    runs = [(m, it) for m in args.models.split(",") if m
            for it in ([4] if m == "rt" else [int(i) for i in args.iters.split(",")])]
    common = dict(threads=args.threads, cache_dir=cache, calibration_pairs=args.calibration_pairs)
    for model, iters in runs:
        label = {"rt": "RT-MonSter++ ViT-S", "monster": f"MonSter++ ViT-S {iters} iters",
                 "default": f"shipped default (monsterpp_tiny) {iters} iters"}[model]
        print(f"\n{label}: runtime:precision   wall s (x eager)   first s   peak RSS MiB (x eager)   "
              f"mean/max |diff| px", flush=True)
        base = ref = None
        for config in configs:
            runtime, precision = config.split(":")
            kw = dict(common, model=model, layout=LAYOUTS[model], runtime=runtime, precision=precision,
                      iters=iters, size=[h, w], repeats=args.repeats, pairs=0, out=str(tmp / f"{model}{iters}.npy"))
            if runtime != "torch":
                prep = _child(**dict(kw, prepare=True))  # export/convert/quantise: not measured below
                if "error" in prep:
                    print(f"  {config:22s} failed: {prep['error']}", flush=True)
                    continue
            r = _child(**dict(kw, prepare=False))
            if "error" in r:
                print(f"  {config:22s} failed: {r['error']}", flush=True)
                continue
            disp = np.load(kw["out"])
            if base is None:
                base, ref = r, disp
            d = np.abs(disp - ref)
            print(f"  {config:22s} {r['wall_s']:8.2f} (x{r['wall_s'] / base['wall_s']:.2f})  {r['first_s']:7.2f}   "
                  f"{r['peak_rss_mib']:8.0f} (x{r['peak_rss_mib'] / base['peak_rss_mib']:.2f})   "
                  f"{d.mean():.2e} / {d.max():.2e}", flush=True)
    if args.tensorrt:
        from monsterpp.export import export_onnx
        from monsterpp.export.staged import export_stages
        from monsterpp.testing import parity_model

        onnx_path = str(tmp / "rt.onnx")
        export_onnx(parity_model("rt_vits", 0), onnx_path, h, w)
        print(f"\nTensorRT, RT-MonSter++ ViT-S {h}x{w}: {_tensorrt(onnx_path, (h, w), args.repeats)}")
        stages = tmp / "monster_stages"
        export_stages(parity_model("monster_vits", 0), stages, h, w)
        iters = [int(i) for i in args.iters.split(",")]
        print(f"TensorRT, MonSter++ ViT-S {h}x{w}: {_tensorrt('', (h, w), args.repeats, str(stages), iters)}")
    else:
        print("\nTensorRT fp16 (RT-MonSter++ ViT-S; MonSter++ ViT-S stage graphs): unrun (pass --tensorrt on a "
              "machine with a CUDA GPU)")
    if args.accuracy_pairs:
        ah, aw = args.accuracy_size
        print(f"\nshipped default model on {args.accuracy_pairs} held-out generated scenes ({ah}x{aw}): "
              "EPE px (x eager)   mean |diff| to eager fp32 px", flush=True)
        base = ref = None
        for config in configs:
            runtime, precision = config.split(":")
            if "+" in runtime:
                continue
            out = str(tmp / "acc.npy")
            r = _child(**dict(common, model="default", layout=None, runtime=runtime, precision=precision, iters=None,
                              size=[ah, aw], repeats=1, pairs=args.accuracy_pairs, out=out, prepare=False))
            if "error" in r:
                print(f"  {config:22s} failed: {r['error']}", flush=True)
                continue
            disp = np.load(out)
            if base is None:
                base, ref = r, disp
            print(f"  {config:22s} {r['epe']:.3f} (x{r['epe'] / base['epe']:.3f})   {np.abs(disp - ref).mean():.3f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
