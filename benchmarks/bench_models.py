"""Forward latency and peak memory of MonSter++ and RT-MonSter++ on this machine.

Each measurement runs in a fresh subprocess so peak resident memory (ru_maxrss) belongs to
that model alone; the accuracy model is the baseline the ratios refer to. Random weights (speed
does not depend on their values).

    python benchmarks/bench_models.py [--height 384 --width 1248 --iters 32 --rt-iters 4
                                       --encoder vits --device cpu --repeats 2 --threads N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

_CHILD = r"""
import json, resource, sys, time, torch
import monsterpp
args = json.loads(sys.argv[1])
if args["threads"]:
    torch.set_num_threads(args["threads"])
dev = torch.device(args["device"])
name = "rt_monsterpp" if args["variant"] == "rt" else "monsterpp_" + args["encoder"]
model = monsterpp.create_model(name).to(dev).eval()
g = torch.Generator().manual_seed(0)
left = (torch.rand(1, 3, args["height"], args["width"], generator=g) * 255).to(dev)
right = torch.roll(left, shifts=-8, dims=-1)
def sync():
    if dev.type == "cuda":
        torch.cuda.synchronize()
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
if dev.type == "cuda":
    torch.cuda.reset_peak_memory_stats()
times = []
with torch.inference_mode():
    model(left, right, iters=args["iters"])  # warm-up
    sync()
    for _ in range(args["repeats"]):
        t = time.perf_counter(); model(left, right, iters=args["iters"]); sync()
        times.append(time.perf_counter() - t)
out = {"seconds": min(times), "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
       "params_m": sum(p.numel() for p in model.parameters()) / 1e6, "threads": torch.get_num_threads()}
if dev.type == "cuda":
    out["peak_cuda_mib"] = torch.cuda.max_memory_allocated() / 2**20
    out["device_name"] = torch.cuda.get_device_name()
print(json.dumps(out))
"""


def measure(**kw) -> dict:
    res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(kw)], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"benchmark child failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=1248)
    ap.add_argument("--iters", type=int, default=32, help="accuracy-model GRU iterations")
    ap.add_argument("--rt-iters", type=int, default=4)
    ap.add_argument("--encoder", default="vits")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = default)")
    ap.add_argument("--only", choices=["monster", "rt"], default=None)
    a = ap.parse_args(argv)
    common = dict(height=a.height, width=a.width, device=a.device, repeats=a.repeats, threads=a.threads, encoder=a.encoder)
    rows = {}
    if a.only in (None, "monster"):
        rows["MonSter++ " + a.encoder] = measure(variant="monster", iters=a.iters, **common)
    if a.only in (None, "rt"):
        rows["RT-MonSter++ vits"] = measure(variant="rt", iters=a.rt_iters, **common)
    print(f"{a.height}x{a.width}, device {a.device}" + (f" ({next(iter(rows.values())).get('device_name')})" if a.device.startswith("cuda") else "")
          + f", threads {next(iter(rows.values()))['threads']}")
    base = next(iter(rows.values()))
    for name, r in rows.items():
        mem = f"peak RSS {r['peak_rss_mib']:.0f} MiB" + (f", peak CUDA {r['peak_cuda_mib']:.0f} MiB" if "peak_cuda_mib" in r else "")
        print(f"  {name:22s} {r['params_m']:6.1f}M params  {r['seconds'] * 1000:9.1f} ms  {mem}"
              f"  time ratio vs first {r['seconds'] / base['seconds']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
