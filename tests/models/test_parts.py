"""The models' shared base (monsterpp.models.parts): one mutual step, one context split, inference options."""

import pytest
import torch
import torch.nn.functional as F

from monsterpp.core.config import rt_config, tiny_config
from monsterpp.layers import ConvGRU
from monsterpp.layers.blocks import LeanBlock, lean_inference
from monsterpp.models import MonSter, MonSterMVS
from monsterpp.models.base import AccuracyParts
from monsterpp.models.factory import build_model
from monsterpp.models.parts import StereoGeometry, StereoParts, coords_grid
from monsterpp.models.rt import RTMonSter
from monsterpp.testing import parity_model


def _pair(h=64, w=128, seed=0):
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(1, 3, h, w, generator=g) * 255
    return left, torch.roll(left, shifts=-6, dims=-1)


def _tiny(**options):
    torch.manual_seed(0)
    return build_model(tiny_config(), **options).eval()


def test_all_models_derive_from_one_base_and_do_not_redefine_its_steps():
    for cls in (MonSter, MonSterMVS, RTMonSter):
        assert issubclass(cls, StereoParts)
        for name in ("mutual_step", "context_split", "freeze_bn", "set_inference_options"):
            assert getattr(cls, name) is getattr(StereoParts, name), (cls.__name__, name)
    assert issubclass(MonSter, AccuracyParts) and not issubclass(RTMonSter, AccuracyParts)


def test_mutual_step_is_the_one_both_models_run(monkeypatch):
    calls = []
    real = StereoParts.mutual_step

    def spy(self, *args, **kwargs):
        calls.append((type(self).__name__, kwargs.get("update_coarse", True)))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(StereoParts, "mutual_step", spy)
    left, right = _pair()
    with torch.inference_mode():
        _tiny()(left, right, iters=6)                     # tiny: 4 mutual iterations of 6
        parity_model("rt_vits", 0)(left, right)           # RT: the last 1/4 iteration only
    assert calls == [("MonSter", True)] * 4 + [("RTMonSter", False)]


def test_context_split_and_coords_grid():
    model = _tiny()
    ctx = [torch.randn(1, m.in_channels, 4, 6) for m in model.context_zqr]
    net, context = model.context_split(ctx)
    for c, h, zqr, conv in zip(ctx, net, context, model.context_zqr):
        torch.testing.assert_close(h, torch.tanh(c), rtol=0, atol=0)
        torch.testing.assert_close(torch.cat(zqr, 1), conv(F.relu(c)), rtol=0, atol=0)
        assert len(zqr) == 3
    grid = coords_grid(2, 3, 5, torch.device("cpu"))
    assert grid.shape == (2, 3, 5, 1) and grid.dtype == torch.float32
    assert torch.equal(grid[1, 2, :, 0], torch.arange(5.0))


def _switches(model):
    lean = {m.lean for m in model.modules() if isinstance(m, LeanBlock)}
    fused = {m.fused for m in model.modules() if isinstance(m, ConvGRU)}
    return lean, fused


def test_inference_options_default_to_the_fast_path_and_reach_the_blocks():
    model = _tiny()
    assert (model.release_volumes, model.lean_inference, model.fused_gru) == (True, True, True)
    assert _switches(model) == ({True}, {True})
    base = _tiny(**MonSter.baseline_options())
    assert (base.release_volumes, base.lean_inference, base.fused_gru) == (False, False, False)
    assert _switches(base) == ({False}, {False})
    base.set_inference_options(fused_gru=True)
    assert _switches(base) == ({False}, {True}) and not base.release_volumes
    with pytest.raises(TypeError, match="release_volumes"):
        build_model(rt_config("vits"), release_volumes=False)  # RT holds no volume to release
    with pytest.raises(TypeError, match="no inference option fast"):
        model.set_inference_options(fast=True)
    assert RTMonSter.baseline_options() == {"lean_inference": False, "fused_gru": False}


def test_lean_path_only_without_autograd():
    with torch.inference_mode():
        assert lean_inference() and lean_inference(True) and not lean_inference(False)
    with torch.enable_grad():
        assert not lean_inference(True)


@pytest.mark.parametrize("layout", ["rt_vits", "tiny"])
def test_baseline_options_give_the_same_disparity(layout):
    left, right = _pair(seed=1)
    if layout == "tiny":
        fast, base = _tiny(), _tiny(**MonSter.baseline_options())
        kw = dict(iters=6)
    else:
        fast = parity_model(layout, 0)
        base = parity_model(layout, 0, options=RTMonSter.baseline_options())
        kw = {}
    with torch.inference_mode():
        a = fast(left, right, **kw)
        b = base(left, right, **kw)
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("release", [True, False])
def test_release_volumes_option_frees_the_lookup_before_the_full_resolution_steps(monkeypatch, release):
    released = []
    real = StereoGeometry.release
    monkeypatch.setattr(StereoGeometry, "release", lambda self: (released.append(1), real(self)))
    left, right = _pair(seed=2)
    with torch.inference_mode():
        _tiny(release_volumes=release)(left, right, iters=6)
    assert released == ([1] if release else [])
