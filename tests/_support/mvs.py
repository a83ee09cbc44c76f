"""Small helpers of the MVS harness tests: a PLY reader and contract stand-ins."""

from __future__ import annotations

import numpy as np
import torch


def read_ply(path: str) -> np.ndarray:
    """Vertices of a binary little-endian PLY with float/uchar properties, as a structured array."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[1] == "format binary_little_endian 1.0", header[1]
    n = int(next(line for line in header if line.startswith("element vertex")).split()[-1])
    props = [line.split() for line in header if line.startswith("property")]
    dt = np.dtype([(p[2], "<f4" if p[1] == "float" else "u1") for p in props])
    assert len(data) - end == n * dt.itemsize
    return np.frombuffer(data, dt, count=n, offset=end)


def ply_points(path: str) -> np.ndarray:
    v = read_ply(path)
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)


class ContractModel(torch.nn.Module):
    """A stand-in for the MVS model with the forward contract; its depth comes from ``fn``."""

    task = "mvs"  # what MonSterMVS declares
    supports_confidence = True

    def __init__(self, fn):
        super().__init__()
        self.fn = fn
        self.calls = []
        self.w = torch.nn.Parameter(torch.zeros(1))

    def forward(self, images, intrinsics, poses, depth_range, iters=None, test_mode=True, return_confidence=False):
        assert images.dim() == 5 and images.shape[-1] % 32 == 0 and images.shape[-2] % 32 == 0
        self.calls.append({"shape": tuple(images.shape), "iters": iters, "test_mode": test_mode,
                           "return_confidence": return_confidence, "depth_range": depth_range.clone()})
        depth, conf = self.fn(images, intrinsics, poses, depth_range)
        return (depth, conf) if return_confidence else depth


class StereoLike(torch.nn.Module):
    def forward(self, left, right, iters=None, test_mode=True):
        return left[:, :1]
