"""``monsterpp mvs --fuse`` on a generated COLMAP scene: how close do the fused points lie to the true surfaces?

Renders :func:`monsterpp.data.scenes.make_multiview_scene`, writes it as a COLMAP project (images,
sparse model with 3-D points), runs the real command line on it and measures the distance of every
fused point to the nearest true surface. The depth comes from a method chosen with ``--method``:

* ``oracle`` (default): :class:`monsterpp.mvs.synthetic.SceneOracle`, the exact depth at the working
  resolution: what is left is the error of the harness itself (resizing, intrinsics, poses,
  COLMAP's half-pixel convention, fusion's bilinear re-projection and depth averaging);
* ``planesweep`` or ``model --weights W``: a real method on the same scene.

    python benchmarks/mvs_fuse_synthetic.py [--views 8 --height 240 --width 320 --seed 0]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile

import numpy as np

from monsterpp.cli import main as cli_main
from monsterpp.methods import MVS_METHODS
from monsterpp.mvs.synthetic import SceneOracle, surface_distance, write_synthetic_colmap


def read_ply_points(path: str) -> np.ndarray:
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    n = int(next(x for x in header if x.startswith("element vertex")).split()[-1])
    props = [x.split() for x in header if x.startswith("property")]
    dt = np.dtype([(p[2], "<f4" if p[1] == "float" else "u1") for p in props])
    v = np.frombuffer(data, dt, count=n, offset=end)
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--num-views", type=int, default=5, help="views per prediction")
    ap.add_argument("--method", default="oracle")
    ap.add_argument("--weights")
    ap.add_argument("--binary", action="store_true", help="write the COLMAP model as .bin")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the files")
    a = ap.parse_args()
    root = a.keep or tempfile.mkdtemp(prefix="mvs_fuse_")
    try:
        return run(a, root)
    finally:
        if not a.keep:
            shutil.rmtree(root, ignore_errors=True)


def run(a: argparse.Namespace, root: str) -> int:
    info = write_synthetic_colmap(root, a.views, a.height, a.width, seed=a.seed, binary=a.binary)
    oracle = SceneOracle(a.views, a.height, a.width, seed=a.seed)
    MVS_METHODS.register("oracle", lambda o: oracle, replace=True)
    out = os.path.join(root, "out")
    argv = ["mvs", "--colmap", info["colmap"], "--images", info["images"], "--out", out, "--fuse", "--no-progress",
            "--num-views", str(a.num_views), "--method", a.method] + (["--weights", a.weights] if a.weights else [])
    print("running: monsterpp " + " ".join(argv), flush=True)
    rc = cli_main(argv)
    if rc:
        return rc
    pts = read_ply_points(os.path.join(out, "fused.ply"))
    d = surface_distance(oracle.scene, pts)
    span = float(np.linalg.norm(pts.max(0) - pts.min(0))) if len(pts) else float("nan")
    print(f"scene: {a.views} views of {a.width}x{a.height}, seed {a.seed}; fused points: {len(pts)} "
          f"(extent {span:.2f} scene units)")
    print(f"point-to-surface distance: median {np.median(d):.3g}, mean {d.mean():.3g}, 90th pct "
          f"{np.percentile(d, 90):.3g}, 99th pct {np.percentile(d, 99):.3g}, max {d.max():.3g} (scene units)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
