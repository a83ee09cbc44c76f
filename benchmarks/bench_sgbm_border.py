"""SGBM baseline of ``monsterpp evaluate``: invalid pixels before / after using ``ndisp`` and left padding.

Writes generated scenes (:func:`monsterpp.data.scenes.render_stereo_pair`, exact disparity) in the
Middlebury 2014 layout with a ``calib.txt`` giving ``ndisp``, and scores three SGBM settings with the
official Middlebury metrics: OpenCV's 192 disparities without padding (the old baseline), the
calibration's ``ndisp`` without padding, and ``ndisp`` with the left border padded (the default now).

    python benchmarks/bench_sgbm_border.py [--sizes 320x160:40:48 741x500:100:128]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile


def write_scene(root: str, h: int, w: int, max_disp: float, ndisp: int, seed: int = 11) -> None:
    import numpy as np

    from monsterpp.data.scenes import render_stereo_pair
    from monsterpp.io.formats import write_image, write_pfm

    r = render_stereo_pair(h, w, seed=seed, max_disp=max_disp, low_texture_prob=0.0)
    sd = os.path.join(root, "Generated-perfect")
    os.makedirs(sd)
    write_image(os.path.join(sd, "im0.png"), r["left"])
    write_image(os.path.join(sd, "im1.png"), r["right"])
    write_pfm(os.path.join(sd, "disp0.pfm"), np.where(r["valid"], r["disp"], np.inf).astype(np.float32))
    k = f"[{r['focal']} 0 {(w - 1) / 2}; 0 {r['focal']} {(h - 1) / 2}; 0 0 1]"
    with open(os.path.join(sd, "calib.txt"), "w") as f:
        f.write(f"cam0={k}\ncam1={k}\ndoffs=0\nbaseline=1000\nwidth={w}\nheight={h}\nndisp={ndisp}\nisint=0\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["320x160:40:48", "741x500:100:128"],
                   help="WxH:max_disp:ndisp per scene")
    args = p.parse_args()
    from monsterpp.eval import evaluate as EV
    from monsterpp.methods import SGBMPredictor

    settings = [("192, no pad", lambda: SGBMPredictor(192, pad_left=False)),
                ("ndisp, no pad", lambda: SGBMPredictor(None, pad_left=False)),
                ("ndisp + pad", lambda: SGBMPredictor(None))]
    print(f"{'scene':<22} " + "  ".join(f"{n:>22}" for n, _ in settings))
    print(f"{'':<22} " + "  ".join(f"{'invalid-all / bad2-all':>22}" for _ in settings))
    for spec in args.sizes:
        size, md, nd = spec.split(":")
        w, h = (int(v) for v in size.split("x"))
        with tempfile.TemporaryDirectory() as root:
            write_scene(root, h, w, float(md), int(nd))
            cells = []
            for _, make in settings:
                m = EV.evaluate(make(), "middlebury2014", root, progress=False)["metrics"]
                cells.append(f"{m['invalid-all']:>9.1f}% / {m['bad2-all']:>7.1f}%")
        print(f"{f'{w}x{h} ndisp={nd}':<22} " + "  ".join(f"{c:>22}" for c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
