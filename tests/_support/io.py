"""Shared helpers for the I/O, inference and CLI tests (kept out of conftest.py on purpose)."""

from __future__ import annotations

import importlib.util
import os
import struct
import zlib
from types import SimpleNamespace
from typing import List, Optional

import numpy as np
import torch

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAMPLE_DIR = os.path.join(REPO_ROOT, "assets", "sample")


def png_bytes(pixels: np.ndarray, color_type: int, bit_depth: int) -> bytes:
    """Hand-build a PNG (no filtering) so tests control exactly what a reader sees.

    ``pixels`` is ``(H, W, C)``; for 16-bit data it is written big-endian, as PNG requires.
    """
    h, w = pixels.shape[:2]
    dtype = ">u2" if bit_depth == 16 else "u1"
    rows = b"".join(b"\x00" + np.ascontiguousarray(pixels[i], dtype=dtype).tobytes() for i in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")


class FakeStereoModel(torch.nn.Module):
    """Stands in for a loaded MonSter++ model, following the same call contract.

    Its disparity is a known per-pixel function of the left image, ``mean(RGB) / 8 + 0.5 * iters``, so a
    test can tell whether padding was cropped back at exactly the right place (a shifted crop would
    return a neighbour's value) and whether ``iters`` reached the model.
    """

    def __init__(self, iters: int = 4, max_disp: int = 192) -> None:
        super().__init__()
        self.config = SimpleNamespace(iters=iters, max_disp=max_disp)
        self.scale = torch.nn.Parameter(torch.tensor(1.0))  # gives the model a device
        self.calls: List[dict] = []
        self.eval()

    def forward(self, left: torch.Tensor, right: torch.Tensor, iters: Optional[int] = None,
                test_mode: bool = True, max_disp: Optional[int] = None) -> torch.Tensor:
        assert left.dtype == torch.float32 and right.dtype == torch.float32
        assert left.shape == right.shape and left.dim() == 4 and left.shape[1] == 3
        assert left.shape[-2] % 32 == 0 and left.shape[-1] % 32 == 0, tuple(left.shape)
        self.calls.append(dict(shape=tuple(left.shape), iters=iters, max_disp=max_disp, test_mode=test_mode,
                               grad=torch.is_grad_enabled(), training=self.training, device=left.device))
        used_iters = self.config.iters if iters is None else iters
        return self.scale * left.mean(dim=1, keepdim=True) / 8.0 + 0.5 * used_iters


def expected_fake_disparity(left_rgb: np.ndarray, iters: int = 4) -> np.ndarray:
    """What :class:`FakeStereoModel` returns for a uint8 ``(H, W, 3)`` left image."""
    return (left_rgb.astype(np.float32).mean(axis=2) / np.float32(8.0) + np.float32(0.5 * iters)).astype(np.float32)


def random_rgb(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def load_sample_generator():
    """Import scripts/make_sample_pair.py (scripts/ is not a package)."""
    path = os.path.join(REPO_ROOT, "scripts", "make_sample_pair.py")
    spec = importlib.util.spec_from_file_location("make_sample_pair", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


class FakeLoader(tuple):
    """A fake checkpoint loader for ``cli.main(load_model=...)`` (:attr:`load`), with a weights file that
    is never read. Unpacks to ``(weights path, records)``: one record per load, ``record(path, device,
    max_disp, model)`` of the model ``make()`` built (default: the model itself)."""

    def __new__(cls, weights, make, record=None):
        weights.write_bytes(b"never read by the fake loader")
        records: List = []
        self = super().__new__(cls, (str(weights), records))

        def load(path, *, device, max_disp):
            model = make()
            records.append(model if record is None else record(path, device, max_disp, model))
            return model

        self.load = load
        return self
