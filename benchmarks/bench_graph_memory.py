"""Where OpenVINO's time and memory go, stage graph by stage graph: loading each compiled graph from the blob
cache against compiling it afresh, and the resident memory its load, its infer request and a run add, and
what ``CompiledModel.release_memory()`` gives back.

    python benchmarks/bench_graph_memory.py [--model default|monster] [--size 256x512] [--threads 2]
        [--cache-dir DIR]

``default``: the shipped default model; ``monster``: MonSter++ ViT-S with weights of the official layout
from the parity rule. The stage graphs are exported into the cache first (not measured). Then, in a new
process per mode, each graph in turn: ``blob`` (OpenVINO's compiled-model cache filled by a first process),
``compile`` (no cache). Printed per graph: seconds to load, and, for the blob mode, MiB of resident memory
added by the load, the infer request and one run on random inputs, and MiB given back by ``release_memory``.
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
import openvino as ov
from monsterpp.runtimes.cache import CacheEntry
from monsterpp.runtimes.sessions import OPENVINO_CONFIG
a = json.loads(sys.argv[1])
entry = CacheEntry.open(a["entry"])
def rss():
    return int(open("/proc/self/status").read().split("VmRSS:")[1].split()[0]) / 1024
config = dict(OPENVINO_CONFIG, INFERENCE_PRECISION_HINT="f32", INFERENCE_NUM_THREADS=a["threads"])
out = {}
keep = []
for graph in a["graphs"]:
    core = ov.Core()
    if a["mode"] == "blob":
        core.set_property({"CACHE_DIR": a["blobs"]})
    r0 = rss(); t = time.perf_counter()
    compiled = core.compile_model(str(entry.artefact("openvino") / f"{graph}.xml"), "CPU", config)
    load = time.perf_counter() - t
    r1 = rss(); request = compiled.create_infer_request(); r2 = rss()
    feeds = {i.get_any_name(): np.random.rand(*i.get_shape()).astype(np.float32) for i in compiled.inputs}
    r3 = rss(); request.infer(feeds, share_inputs=True); r4 = rss()
    compiled.release_memory(); r5 = rss()
    keep.append((compiled, request))
    del feeds
    out[graph] = {"load_s": load, "load_mib": r1 - r0, "request_mib": r2 - r1, "run_mib": r4 - r3,
                  "released_mib": r4 - r5}
print(json.dumps(out))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="default", choices=("default", "monster"))
    ap.add_argument("--size", type=size_arg, default=(256, 512))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cache-dir", help="export cache (default: a new temporary folder)")
    args = ap.parse_args()
    h, w = args.size
    import monsterpp
    from monsterpp.runtimes import make_runtime
    from monsterpp.runtimes.build import cache_key, weights_id
    from monsterpp.runtimes.cache import CacheEntry, cache_root
    from monsterpp.testing import parity_model

    cache = args.cache_dir or tempfile.mkdtemp(prefix="bench_graph_memory_")
    model = monsterpp.load_model("default") if args.model == "default" else parity_model("monster_vits", 0)
    predictor = monsterpp.Predictor(model, runtime=make_runtime("openvino", threads=args.threads, cache_dir=cache))
    shape = (h + (-h) % 32, w + (-w) % 32)
    confidence = bool(getattr(model, "supports_confidence", False))
    graphs = predictor.stages.stage_graphs(shape, confidence, False)  # exported into the cache if need be
    names = list(graphs.manifest["graphs"])
    key = cache_key(model, weights_id(model), shape, iters=None, max_disp=None, confidence=confidence, staged=True)
    entry = CacheEntry(cache_root(cache), key).path
    blobs = tempfile.mkdtemp(prefix="bench_graph_memory_blobs_")
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OMP_NUM_THREADS=str(args.threads))

    def child(mode: str) -> dict:
        a = {"entry": str(entry), "graphs": names, "mode": mode, "blobs": blobs, "threads": args.threads}
        res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(a)], capture_output=True, text=True, env=env)
        if res.returncode != 0:
            raise SystemExit((res.stderr.strip().splitlines() or ["failed"])[-1])
        return json.loads(res.stdout.strip().splitlines()[-1])

    child("blob")  # fills the blob cache
    cached, fresh = child("blob"), child("compile")
    print(f"bench_graph_memory: {args.model} model, {h}x{w}, {args.threads} threads, OpenVINO f32")
    print(f"{'graph':<12} {'load from blob s':>16} {'compile s':>10} {'load MiB':>9} {'request MiB':>12} "
          f"{'run MiB':>8} {'released MiB':>13}")
    for g in names:
        c, f = cached[g], fresh[g]
        print(f"{g:<12} {c['load_s']:>16.2f} {f['load_s']:>10.2f} {c['load_mib']:>9.0f} {c['request_mib']:>12.0f} "
              f"{c['run_mib']:>8.0f} {c['released_mib']:>13.0f}")
    total = lambda d, k: sum(v[k] for v in d.values())
    print(f"{'all':<12} {total(cached, 'load_s'):>16.2f} {total(fresh, 'load_s'):>10.2f} "
          f"{total(cached, 'load_mib'):>9.0f} {total(cached, 'request_mib'):>12.0f} {total(cached, 'run_mib'):>8.0f} "
          f"{total(cached, 'released_mib'):>13.0f}")


if __name__ == "__main__":
    main()
