"""monsterpp.mono.align: the global scale/shift alignment against least squares."""

import pytest
import torch

from monsterpp.mono import align_scale_shift


def _official_align_reference(mono, stereo):
    """Float64 re-statement of the official rule, one sample at a time."""
    x = mono.flatten().double()
    y = stereo.flatten().double()
    thr = torch.sort(x).values[int(0.2 * x.numel())]
    m = (y > 0) & (x > 1e-2) & (x > thr)
    X = torch.stack([x[m], torch.ones_like(x[m])], 1)
    A = X.T @ X + 1e-6 * torch.eye(2, dtype=torch.float64)
    s, t = torch.linalg.solve(A, X.T @ y[m])
    return s * mono.double() + t


def test_alignment_matches_least_squares_per_sample():
    torch.manual_seed(2)
    mono = torch.rand(2, 1, 16, 24) * 3
    stereo = torch.stack([2.5 * mono[0] + 4, -1.0 * mono[1] + 10]) + 0.05 * torch.randn(2, 1, 16, 24)
    stereo[0, 0, :2] = -1  # excluded by stereo > 0
    out = align_scale_shift(mono, stereo)
    for i in range(2):
        ref = _official_align_reference(mono[i], stereo[i])
        assert torch.allclose(out[i].double(), ref, atol=1e-4), (out[i] - ref).abs().max()


def test_alignment_solvers_agree_when_well_conditioned():
    torch.manual_seed(3)
    mono = torch.rand(2, 1, 20, 30) * 2 + 0.5
    stereo = 30 * mono + 5 + torch.randn_like(mono)
    a = align_scale_shift(mono, stereo, solver="stable")
    b = align_scale_shift(mono, stereo, solver="official")
    ref = torch.stack([_official_align_reference(mono[i], stereo[i]) for i in range(2)])
    assert torch.allclose(a.double(), ref, rtol=1e-5, atol=1e-4)
    # the official rule solves the normal equations in float32: a relative error of about cond(X^T X) * eps
    # (2.4e-5 on an AVX2 CPU, whose summation order differs from AVX-512's), so the bound is looser
    assert torch.allclose(b.double(), ref, rtol=1e-4, atol=1e-4)
    assert not torch.equal(a, b)  # two different solvers, not one called twice
    with pytest.raises(ValueError, match="solver"):
        align_scale_shift(mono, stereo, solver="magic")


def test_alignment_empty_mask_gives_zero_like_official():
    mono = torch.full((1, 1, 4, 4), 0.001)  # all below the 1e-2 floor
    for solver in ("stable", "official"):
        assert torch.equal(align_scale_shift(mono, torch.ones_like(mono), solver=solver), torch.zeros_like(mono))


def test_numpy_arrays_are_aligned_as_tensors_are():
    """The graph runtimes' monocular maps are numpy: the same mask and solver, float32, to rounding."""
    import numpy as np

    torch.manual_seed(4)
    mono = torch.rand(2, 1, 24, 40) * 2 + 0.1
    stereo = torch.stack([7.0 * mono[0] - 1.0, 0.5 * mono[1] + 3.0]) + 0.1 * torch.randn(2, 1, 24, 40)
    stereo[1, 0, :3] = 0.0  # excluded
    want = align_scale_shift(mono, stereo).numpy()
    got = align_scale_shift(mono.numpy(), stereo.numpy())
    assert isinstance(got, np.ndarray) and got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="'stable' solver"):
        align_scale_shift(mono.numpy(), stereo.numpy(), solver="official")
