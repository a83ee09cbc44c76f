"""Sharded, resumable runs: the work of ``predict``, ``evaluate`` and ``mvs`` split by rank under ``torchrun``.

Each rank (:class:`~monsterpp.core.distributed.ShardEnv`) takes one contiguous block of the work items, in
their order (:func:`shard_range`, the same for every run with the same items and world size), so a warm
start or a colour scale carries over within a block and stops at its edges. Each rank's device is
:func:`monsterpp.core.device.resolve_device` with its environment.

``skip_existing`` is a filter on complete outputs: every output is written atomically and the file a run
writes last for an item marks it complete, so an item is either complete (kept, skipped) or redone.
:class:`RunSummary` counts what was done, skipped and failed, and merges the ranks' counts.
:class:`ResultStore` keeps per-item arrays (``evaluate``'s predictions) in a folder, atomically.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from typing import Iterable, List, Optional, Sequence, Tuple, TypeVar

import numpy as np

from monsterpp.core.distributed import ShardEnv

__all__ = ["shard_range", "shard", "RunSummary", "ResultStore"]

T = TypeVar("T")


def shard_range(n: int, rank: int, world_size: int) -> range:
    """Rank ``rank``'s contiguous block of ``n`` items: blocks in rank order, sizes differing by at most one."""
    return range(rank * n // world_size, (rank + 1) * n // world_size)


def shard(items: Sequence[T], env: ShardEnv) -> List[T]:
    """This rank's block of ``items`` (:func:`shard_range`)."""
    return [items[i] for i in shard_range(len(items), env.rank, env.world_size)]


@dataclass
class RunSummary:
    """What a run did with its items: ``done``, ``skipped`` (complete already) and ``failed`` (name, reason)."""

    done: int = 0
    skipped: int = 0
    failed: List[Tuple[str, str]] = field(default_factory=list)

    @classmethod
    def merge(cls, parts: Iterable["RunSummary"]) -> "RunSummary":
        out = cls()
        for p in parts:
            out.done += p.done
            out.skipped += p.skipped
            out.failed += p.failed
        return out

    @property
    def total(self) -> int:
        return self.done + self.skipped + len(self.failed)

    def line(self, unit: str = "item") -> str:
        """``done 3, skipped 2 (complete already), failed 0 of 5 pairs``."""
        plural = unit if self.total == 1 else unit + "s"
        return (f"done {self.done}, skipped {self.skipped} (complete already), failed {len(self.failed)} "
                f"of {self.total} {plural}")


class ResultStore:
    """Per-item arrays in ``folder``: ``KEY.npz`` with ``value`` (an array), ``name`` and ``runtime_s``,
    each written atomically, so a stored item is complete."""

    def __init__(self, folder: str) -> None:
        self.folder = os.fspath(folder)

    def path(self, key: int) -> str:
        return os.path.join(self.folder, f"{int(key):08d}.npz")

    def has(self, key: int) -> bool:
        return os.path.isfile(self.path(key))

    def save(self, key: int, name: str, value: np.ndarray, runtime_s: float) -> None:
        from monsterpp.io.formats import atomic_write

        os.makedirs(self.folder, exist_ok=True)
        buf = io.BytesIO()
        np.savez(buf, value=np.asarray(value), name=np.asarray(name), runtime_s=np.asarray(float(runtime_s)))
        with atomic_write(self.path(key)) as f:
            f.write(buf.getvalue())

    def load(self, key: int, name: Optional[str] = None) -> Tuple[np.ndarray, float]:
        """``(value, runtime_s)`` of item ``key``; ``name`` (when given) must be the stored one."""
        from monsterpp.io.formats import FormatError

        p = self.path(key)
        try:
            with np.load(p, allow_pickle=False) as z:
                value, stored, dt = z["value"], str(z["name"]), float(z["runtime_s"])
        except FileNotFoundError:
            raise FormatError(f"{p} is missing: the rank that held item {key} did not finish") from None
        except (OSError, ValueError, KeyError) as e:
            raise FormatError(f"cannot read {p}: {e}") from None
        if name is not None and stored != name:
            raise FormatError(f"{p} holds the result of {stored}, not {name}: the folder holds another run's "
                              "results; give an empty one")
        return value, dt
