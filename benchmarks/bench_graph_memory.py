"""Where OpenVINO's time and memory go, stage graph by stage graph: loading each graph from the blob cache
against compiling it afresh, the resident memory its load (with its infer request) and a run add, and what
``release_memory`` gives back; each graph opened as the library opens it and, beside it, every graph static.

    python benchmarks/bench_graph_memory.py [--model default|monster] [--size 256x512] [--threads 2]
        [--cache-dir DIR] [--calls 10]

``default``: the shipped default model; ``monster``: MonSter++ ViT-S with weights of the official layout
from the parity rule. The stage graphs are exported into the cache first (not measured). Then, in a new
process per run, each graph in turn through :func:`monsterpp.runtimes.sessions.open_graph`: ``blob``
(OpenVINO's compiled-model cache filled by a first process), ``compile`` (no cache). ``library``: the
refinement steps' graphs with their batch left open (``repeated``), as the predictor opens them; ``static``:
every graph static. Printed per graph: seconds to load (from the blob; compiling), MiB of resident memory
added by the load and one run on random inputs, MiB given back by ``release_memory``; then the sums and the
library's ratio to static. Last, each graph's run time opened static and with its batch open, in one
process, ``--calls`` alternating runs of each on the same random inputs: medians, ratio, largest difference.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _args import size_arg

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
import numpy as np
from monsterpp.runtimes.cache import CacheEntry
from monsterpp.runtimes.sessions import open_graph
a = json.loads(sys.argv[1])
folder = CacheEntry.open(a["entry"]).artefact("openvino")
def rss():
    return int(open("/proc/self/status").read().split("VmRSS:")[1].split()[0]) / 1024
out, keep = {}, []
for graph, shape in a["graphs"].items():
    r0 = rss(); t = time.perf_counter()
    sess = open_graph(folder / f"{graph}.xml", "openvino", "fp32", a["threads"],
                      a["blobs"] if a["mode"] == "blob" else None, repeated=graph in a["repeated"])
    load = time.perf_counter() - t
    r1 = rss()
    feeds = {name: np.random.rand(*dims).astype(np.float32) for name, dims in shape.items()}
    r2 = rss(); sess.run(feeds); r3 = rss()
    sess.release(); r4 = rss()
    keep.append(sess)
    del feeds
    out[graph] = {"load_s": load, "load_mib": r1 - r0, "run_mib": r3 - r2, "released_mib": r3 - r4}
print(json.dumps(out))
"""

# Time: each graph opened both ways in one process, `calls` alternating runs each on the same inputs.
_AB = r"""
import json, sys, time
import numpy as np
from monsterpp.runtimes.cache import CacheEntry
from monsterpp.runtimes.sessions import open_graph
a = json.loads(sys.argv[1])
folder = CacheEntry.open(a["entry"]).artefact("openvino")
out = {}
for graph, shape in a["graphs"].items():
    sessions = [open_graph(folder / f"{graph}.xml", "openvino", "fp32", a["threads"], repeated=r) for r in (False, True)]
    feeds = {name: np.random.rand(*dims).astype(np.float32) for name, dims in shape.items()}
    results = [s.run(feeds) for s in sessions]  # the first runs (kernels, buffers): not timed
    diff = max(float(np.abs(results[0][k] - results[1][k]).max()) for k in results[0])
    times = ([], [])
    for i in range(a["calls"]):
        for j in ((0, 1) if i % 2 == 0 else (1, 0)):
            t = time.perf_counter(); sessions[j].run(feeds); times[j].append(time.perf_counter() - t)
    out[graph] = {"static_s": float(np.median(times[0])), "open_s": float(np.median(times[1])), "diff": diff}
    del sessions, results
print(json.dumps(out))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="default", choices=("default", "monster"))
    ap.add_argument("--size", type=size_arg, default=(256, 512))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cache-dir", help="export cache (default: a new temporary folder)")
    ap.add_argument("--calls", type=int, default=10, help="timed runs per graph and way of opening it")
    args = ap.parse_args()
    h, w = args.size
    import openvino as ov

    import monsterpp
    from monsterpp.runtimes import make_runtime
    from monsterpp.runtimes.build import cache_key, weights_id
    from monsterpp.runtimes.cache import CacheEntry, cache_root
    from monsterpp.runtimes.staged import repeated_graphs
    from monsterpp.testing import parity_model

    cache = args.cache_dir or tempfile.mkdtemp(prefix="bench_graph_memory_")
    model = monsterpp.load_model("default") if args.model == "default" else parity_model("monster_vits", 0)
    predictor = monsterpp.Predictor(model, runtime=make_runtime("openvino", threads=args.threads, cache_dir=cache))
    shape = (h + (-h) % 32, w + (-w) % 32)
    confidence = bool(getattr(model, "supports_confidence", False))
    graphs = predictor.stages.stage_graphs(shape, confidence, False)  # exported into the cache if need be
    key = cache_key(model, weights_id(model), shape, iters=None, max_disp=None, confidence=confidence, staged=True)
    entry = CacheEntry(cache_root(cache), key).path
    core = ov.Core()
    shapes = {}
    for g in graphs.manifest["graphs"]:
        m = core.read_model(str(Path(entry) / "openvino" / f"{g}.xml"))
        shapes[g] = {p.output(0).get_any_name(): list(p.get_shape()) for p in m.get_parameters()}
    repeated = sorted(repeated_graphs(graphs.manifest))
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OMP_NUM_THREADS=str(args.threads))

    def child(mode: str, open_batch: bool, blobs: str, code: str = _CHILD) -> dict:
        a = {"entry": str(entry), "graphs": shapes, "mode": mode, "blobs": blobs, "threads": args.threads,
             "repeated": repeated if open_batch else [], "calls": args.calls}
        res = subprocess.run([sys.executable, "-c", code, json.dumps(a)], capture_output=True, text=True, env=env)
        if res.returncode != 0:
            raise SystemExit((res.stderr.strip().splitlines() or ["failed"])[-1])
        return json.loads(res.stdout.strip().splitlines()[-1])

    print(f"bench_graph_memory: {args.model} model, {h}x{w}, {args.threads} threads, OpenVINO f32; "
          f"batch left open in: {', '.join(repeated)}")
    print(f"{'opened':<8} {'graph':<12} {'load from blob s':>16} {'compile s':>10} {'load MiB':>9} {'run MiB':>8} "
          f"{'released MiB':>13}")
    sums = {}
    for label, open_batch in (("library", True), ("static", False)):
        blobs = tempfile.mkdtemp(prefix="bench_graph_memory_blobs_")
        child("blob", open_batch, blobs)  # fills the blob cache
        cached, fresh = child("blob", open_batch, blobs), child("compile", open_batch, blobs)
        for g in shapes:
            c, f = cached[g], fresh[g]
            print(f"{label:<8} {g:<12} {c['load_s']:>16.2f} {f['load_s']:>10.2f} {c['load_mib']:>9.0f} "
                  f"{c['run_mib']:>8.0f} {c['released_mib']:>13.0f}")
        total = lambda d, k: sum(v[k] for v in d.values())
        sums[label] = [total(cached, "load_s"), total(fresh, "load_s"), total(cached, "load_mib"),
                       total(cached, "run_mib"), total(cached, "released_mib")]
        print(f"{label:<8} {'all':<12} {sums[label][0]:>16.2f} {sums[label][1]:>10.2f} {sums[label][2]:>9.0f} "
              f"{sums[label][3]:>8.0f} {sums[label][4]:>13.0f}")
    lib, static = sums["library"], sums["static"]
    print(f"library/static: load from blob {lib[0] / static[0]:.2f}x, compile {lib[1] / static[1]:.2f}x, "
          f"load MiB {lib[2] / max(static[2], 1):.2f}x")
    timed = child("compile", True, "", _AB)
    print(f"\nrun time, median of {args.calls} alternating calls in one process")
    print(f"{'graph':<12} {'static s':>9} {'batch open s':>13} {'open/static':>12} {'max abs diff':>13}")
    for g, t in timed.items():
        print(f"{g:<12} {t['static_s']:>9.3f} {t['open_s']:>13.3f} {t['open_s'] / t['static_s']:>11.2f}x "
              f"{t['diff']:>13.1e}")


if __name__ == "__main__":
    main()
