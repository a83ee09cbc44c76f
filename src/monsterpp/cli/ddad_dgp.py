"""``python -m monsterpp.cli.ddad_dgp``: convert released DDAD (DGP) scenes to the per-frame npz layout AFNet
reads (:func:`monsterpp.data.datasets.ddad_dgp.convert_ddad`)."""

from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    from monsterpp.data.datasets.ddad_dgp import DDAD_CAMERAS

    p = argparse.ArgumentParser(prog="python -m monsterpp.cli.ddad_dgp",
                                description="Convert released DDAD (DGP) scenes to the per-frame npz layout AFNet reads.")
    p.add_argument("dataset_json", help="ddad_train_val/ddad.json")
    p.add_argument("out", help="output root: OUT/{train,val}/<us>_<CAMERA>.npz and OUT/DDAD_video.json")
    p.add_argument("--splits", nargs="+", default=["train", "val"], choices=["train", "val"])
    p.add_argument("--cameras", nargs="+", default=list(DDAD_CAMERAS))
    p.add_argument("--lidar", default="lidar", help="point-cloud datum that makes the depth (default lidar)")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    from monsterpp.data.datasets.base import DatasetLayoutError
    from monsterpp.data.datasets.ddad_dgp import convert_ddad

    a = build_parser().parse_args(argv)
    try:
        path = convert_ddad(a.dataset_json, a.out, a.splits, a.cameras, a.lidar,
                            log=lambda line: print(line, file=sys.stderr))
    except (DatasetLayoutError, OSError, ValueError) as e:
        print(f"monsterpp: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
