"""Warm start: ``init_disp`` replaces the volume regression as the iterations' starting estimate."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import monsterpp
from monsterpp.core.errors import InputError
from monsterpp.inference.oneshot import predict

H, W = 64, 128
ITERS = 2  # MonSter++ iterations (RT-MonSter++ runs its fixed test schedule whatever this is)


@pytest.fixture(scope="module", params=["monsterpp_tiny", "rt_monsterpp"])
def model(request):
    torch.manual_seed(0)
    return monsterpp.create_model(request.param, max_disp=64).eval()


def _pair(seed: int = 0, h: int = H, w: int = W, b: int = 1):
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(b, 3, h, w, generator=g) * 255
    return left, torch.roll(left, shifts=-6, dims=-1)


class _ZeroUpdates:
    """Forward hooks that make every GRU residual (and MonSter++'s final refinement) zero, so the
    output is the starting estimate carried through the upsamplers alone."""

    def __init__(self, model: torch.nn.Module) -> None:
        names = [n for n, _ in model.named_modules() if n.split(".")[-1].startswith("disp_head")]
        if hasattr(model, "refinement"):
            names.append("refinement")
        assert names, "no residual heads found: the hook targets have been renamed"
        mods = dict(model.named_modules())
        self.handles = [mods[n].register_forward_hook(lambda m, i, o: torch.zeros_like(o)) for n in names]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for h in self.handles:
            h.remove()


def test_without_updates_the_output_is_the_given_start(model):
    # Convex upsampling of a constant is that constant away from the zero-padded border. RT-MonSter++
    # upsamples three times (1/16 -> 1/8 -> 1/4 -> 1), which spreads the border effect ~28 px inwards.
    h, w, margin = (64, 128, 16) if model.config.variant == "monster" else (96, 192, 32)
    left, right = _pair(b=2, h=h, w=w)
    start = torch.tensor([12.0, 20.0]).view(2, 1, 1, 1).expand(2, 1, h, w)
    with _ZeroUpdates(model), torch.inference_mode():
        warm = model(left, right, iters=ITERS, init_disp=start)
    assert warm.shape == (2, 1, h, w)
    # A missing rescaling to the coarse level (divide by 4 or 16) would come back 4x or 16x too large.
    interior = warm[..., margin:-margin, margin:-margin]
    torch.testing.assert_close(interior, start[..., margin:-margin, margin:-margin], rtol=0, atol=1e-3)


def test_warm_start_changes_the_result_and_skips_the_regression_head(model):
    left, right = _pair(b=2, seed=1)
    left[1], right[1] = left[0], right[0]
    starts = torch.tensor([5.0, 25.0]).view(2, 1, 1, 1).expand(2, 1, H, W)
    train_iters = 4 if model.config.variant == "rt" else ITERS
    calls = []
    handle = model.classifier.register_forward_hook(lambda m, i, o: calls.append(1))
    try:
        with torch.inference_mode():
            cold = model(left[:1], right[:1], iters=ITERS)
            n_cold = len(calls)
            warm = model(left, right, iters=ITERS, init_disp=starts)
            n_warm = len(calls) - n_cold
            train = model(left[:1], right[:1], iters=train_iters, test_mode=False, init_disp=starts[1:])
            train_cold = model(left[:1], right[:1], iters=train_iters, test_mode=False)
    finally:
        handle.remove()
    assert n_cold == 1 and n_warm == 0
    assert not torch.allclose(warm[0], warm[1]) and not torch.allclose(warm[:1], cold)
    # Training mode still reports (and so supervises) the volume's own regression ...
    torch.testing.assert_close(train.init_disp, train_cold.init_disp, rtol=0, atol=0)
    if model.config.variant == "monster":
        # ... while the iterations ran from the given start (RT's training schedule differs from its test one).
        torch.testing.assert_close(train.disp, warm[1:], rtol=1e-4, atol=1e-3)
    else:
        assert not torch.allclose(train.disp, train_cold.disp)


def test_init_disp_shape_is_checked(model):
    left, right = _pair()
    with pytest.raises(InputError, match=r"init_disp must be \(B, 1, H, W\) = \(1, 1, 64, 128\).*\(1, 1, 32, 64\)"):
        model(left, right, init_disp=torch.zeros(1, 1, 32, 64))
    with pytest.raises(InputError, match="floating-point"):
        model(left, right, init_disp=torch.zeros(1, 1, H, W, dtype=torch.long))


# --------------------------------------------------------------------------------------- predict
class _EchoModel(torch.nn.Module):
    """Returns the warm start it was given: shows how ``predict`` pads it and crops the result back."""

    def __init__(self) -> None:
        super().__init__()
        self.config = None
        self.w = torch.nn.Parameter(torch.zeros(()))
        self.seen = None

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, init_disp=None):
        self.seen = init_disp.clone()
        return init_disp + self.w


def test_predict_pads_the_warm_start_like_the_images():
    h, w = 45, 70
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    start = rng.uniform(1, 40, (h, w)).astype(np.float32)
    m = _EchoModel()
    out = predict(m, left, left, init_disp=start)
    np.testing.assert_array_equal(out, start)  # cropped back at exactly the padded offset
    seen = m.seen[0, 0].numpy()
    assert seen.shape == (64, 96)
    # InputPadder splits 19 rows as 9 + 10 and 26 columns as 13 + 13, replicating the edges.
    np.testing.assert_array_equal(seen[9:54, 13:83], start)
    np.testing.assert_array_equal(seen[0, 0], start[0, 0])
    np.testing.assert_array_equal(seen[:9, 13:83], np.broadcast_to(start[0], (9, w)))
    np.testing.assert_array_equal(seen[-1, -1], start[-1, -1])
    # (B, 1, H, W) tensors and (1, H, W) arrays are taken as well.
    np.testing.assert_array_equal(predict(m, left, left, init_disp=torch.from_numpy(start)[None, None]), start)
    np.testing.assert_array_equal(predict(m, left, left, init_disp=start[None]), start)


def test_predict_rejects_unfit_warm_starts():
    left = np.zeros((40, 50, 3), np.uint8)
    with pytest.raises(InputError, match=r"images' size 40x50.*got shape \(1, 1, 40, 51\)"):
        predict(_EchoModel(), left, left, init_disp=np.zeros((40, 51), np.float32))
    bad = np.zeros((40, 50), np.float32)
    bad[3, 4] = np.nan
    with pytest.raises(InputError, match="NaN or infinite"):
        predict(_EchoModel(), left, left, init_disp=bad)
