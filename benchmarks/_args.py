"""Argument types the benchmarks share."""

from __future__ import annotations

import argparse
from typing import Tuple


def size_arg(text: str, multiple: int = 1) -> Tuple[int, int]:
    """``"HxW"`` -> ``(H, W)``, each at least 64 (and a multiple of ``multiple``), for ``type=``."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW, e.g. 384x1248, got {text!r}") from None
    if h < 64 or w < 64 or h % multiple or w % multiple:
        what = f"multiples of {multiple} and at least 64" if multiple > 1 else "at least 64"
        raise argparse.ArgumentTypeError(f"H and W must be {what}, got {text}")
    return h, w
