"""Training checkpoints: atomic writes, ``weights_only`` loading, discovery, RNG and thread state.

A checkpoint (``<run_dir>/checkpoints/step_XXXXXXXX.pt``) is a dict of tensors and plain values, so it
loads with ``torch.load(weights_only=True)``. Besides model / optimizer / scheduler it holds every
rank's Python, NumPy and torch RNG states and the CPU intra-op thread count the run used: float
reductions on the CPU split their work by thread, so a run resumed with another thread count drifts
from the uninterrupted one by ~1e-4 within a few steps even though every saved state is restored.
"""

from __future__ import annotations

import contextlib
import glob
import os
import logging
import random
from typing import Any, Dict, List, Mapping, Optional

import numpy as np
import torch

from monsterpp.io.formats import atomic_write

from .config import ConfigError

log = logging.getLogger("monsterpp.train")

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "save_checkpoint", "load_checkpoint", "find_checkpoints",
           "latest_checkpoint", "rng_state", "set_rng_state", "remove_stale_temporaries"]

CHECKPOINT_FORMAT = "monsterpp-train"
CHECKPOINT_VERSION = 1

def rng_state(device: torch.device) -> Dict[str, Any]:
    """This process's RNG states in types ``torch.load(weights_only=True)`` accepts."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    st: Dict[str, Any] = {
        "python": random.getstate(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(gauss)},
        "torch": torch.get_rng_state(),
    }
    if device.type == "cuda":
        st["cuda"] = torch.cuda.get_rng_state(device)
    return st


def set_rng_state(st: Mapping[str, Any], device: torch.device) -> None:
    py = st["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = st["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    torch.set_rng_state(st["torch"])
    if device.type == "cuda" and "cuda" in st:
        torch.cuda.set_rng_state(st["cuda"], device)


def save_checkpoint(path: str, state: Mapping[str, Any]) -> str:
    """Write ``state`` with ``torch.save`` atomically (a temporary file beside ``path``, fsync,
    ``os.replace``): ``path`` is either the previous file or the complete new one, never partial."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_write(path) as f:
        torch.save(dict(state), f)
    return path


def load_checkpoint(path: str) -> Dict[str, Any]:
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - corrupt files raise many kinds
        raise ConfigError(f"{path}: not a readable training checkpoint ({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    if not isinstance(obj, dict) or obj.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: not a monsterpp training checkpoint (use model.init for model weights)")
    return obj


def find_checkpoints(run_dir: str) -> List[str]:
    """Checkpoints of a run, oldest first (temporary files of interrupted writes are not listed)."""
    files = glob.glob(os.path.join(run_dir, "checkpoints", "step_*.pt"))
    return sorted(files, key=lambda p: int(os.path.basename(p)[5:-3]) if os.path.basename(p)[5:-3].isdigit() else -1)


def latest_checkpoint(run_dir: str) -> Optional[str]:
    """The newest checkpoint of the run that loads (a corrupt newest one is skipped with a warning)."""
    for path in reversed(find_checkpoints(run_dir)):
        try:
            load_checkpoint(path)
            return path
        except ConfigError as e:
            log.warning("warning: skipping %s", e)
    return None


def remove_stale_temporaries(run_dir: str) -> None:
    for p in glob.glob(os.path.join(run_dir, "checkpoints", ".step_*.tmp")):
        with contextlib.suppress(OSError):
            os.unlink(p)


