"""Model-level behaviour: input checks, batching, overrides, frozen parts, gradients."""

import pytest
import torch

import monsterpp
from monsterpp.core.config import monster_config, rt_config
from monsterpp.core.errors import InputError
from monsterpp.models.checkpoints import load_state_dict_into
from monsterpp.models.factory import build_model
from _support.parity import official_state_dict


@pytest.fixture(scope="module")
def rt_model():
    m = build_model(rt_config("vits"))
    load_state_dict_into(m, official_state_dict("rt_vits", 8))
    return m.eval()


def _pair(b=1, h=64, w=128, seed=0):
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(b, 3, h, w, generator=g) * 255
    return left, torch.roll(left, shifts=-6, dims=-1)


def test_input_errors(rt_model):
    left, right = _pair()
    with pytest.raises(InputError, match=r"equal shape \(B, 3, H, W\), got \(1, 3, 64, 128\) and \(1, 3, 64, 96\)"):
        rt_model(left, right[..., :96])
    with pytest.raises(InputError, match="multiples of 32.*got 64x120"):
        rt_model(left[..., :120], right[..., :120])
    with pytest.raises(InputError, match="max_disp must be a positive multiple of 32, got 100"):
        rt_model(left, right, max_disp=100)
    with pytest.raises(InputError, match="iters >= 4"):
        rt_model(left, right, iters=2, test_mode=False)
    with pytest.raises(InputError, match="at least 64x64 pixels for this model.*got 32x64"):
        build_model(monster_config("vits"))(left[..., :32, :64], right[..., :32, :64])
    with pytest.raises(InputError, match="iters must be >= 1"):
        build_model(monster_config("vits"))(left, right, iters=0)


def test_batch_equals_single(rt_model):
    left, right = _pair(b=2, seed=1)
    with torch.inference_mode():
        both = rt_model(left, right)
        one = rt_model(left[1:], right[1:])
    assert both.shape == (2, 1, 64, 128)
    assert torch.allclose(both[1:], one, atol=1e-3)


def test_max_disp_override_changes_the_volume(rt_model):
    left, right = _pair(seed=2)
    with torch.inference_mode():
        a = rt_model(left, right, max_disp=192)
        b = rt_model(left, right, max_disp=64)
        t = rt_model(left, right, test_mode=False, max_disp=64)
    assert not torch.allclose(a, b)
    assert torch.allclose(t.disp, b, atol=1e-4)


def test_training_outputs_and_frozen_parts():
    torch.manual_seed(0)
    model = build_model(rt_config("vits")).train()
    left, right = _pair(seed=3)
    out = model(left, right, iters=4, test_mode=False)
    assert len(out.disp_preds) == 5 and out.depth_mono.shape == (1, 1, 32, 64)
    loss = sum((p - 10).abs().mean() for p in out.disp_preds)
    loss.backward()
    frozen = [p for n, p in model.named_parameters() if n.startswith(("mono.encoder.", "mono.depth_head."))]
    assert frozen and all(not p.requires_grad and p.grad is None for p in frozen)
    head = model.mono.feature_head.scratch.refinenet1.out_conv.weight
    assert head.requires_grad and head.grad is not None and head.grad.abs().sum() > 0
    assert model.gru_mgr.disp_head.conv2.weight.grad.abs().sum() > 0


def test_monster_short_schedule_runs_without_alignment():
    model = build_model(monster_config("vits")).eval()
    left, right = _pair(seed=4)
    with torch.inference_mode():
        out = model(left, right, iters=3, test_mode=False)
    # 3 iterations, all mutual (fewer than 7): one [mono, stereo] pair each.
    assert len(out.disp_preds) == 6
    assert out.disp.shape == (1, 1, 64, 128) and torch.isfinite(out.disp).all()


@pytest.mark.parametrize("name", ["monsterpp_vits", "rt_monsterpp"])
def test_forward_is_capturable_as_one_graph(name):
    """torch.export fails on host synchronisation and data-dependent control flow; a whole-graph
    capture proves the forward has neither (what graph capture, compile and export need)."""
    model = monsterpp.create_model(name).eval()

    class Wrapped(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, left, right):
            return self.m(left, right, max_disp=64, iters=8 if name.startswith("monster") else 4)

    left, right = _pair(seed=5)
    program = torch.export.export(Wrapped(model), (left, right), strict=False)
    with torch.no_grad():
        assert torch.allclose(program.module()(left, right), Wrapped(model)(left, right), atol=1e-5)


def test_tiny_config_builds_a_narrow_model_within_the_shipping_budget():
    """monsterpp_tiny is the same MonSter++ composition with narrower widths (the embedded default)."""
    from monsterpp.models import MonSter
    m = monsterpp.create_model("monsterpp_tiny")
    assert isinstance(m, MonSter) and m.config.encoder == "vitt" and m.config.mutual_iters == 4
    n = sum(v.numel() for v in m.state_dict().values())
    assert 8e6 < n <= 12.5e6                          # <= 25 MB in float16
    assert m.stem16[0].conv.out_channels == 96 and m.match[1].out_channels == 48
    assert m.gru_mgr.disp_head.conv1.out_channels == 128 and m.refinement.final_conv.in_channels == 16
    left, right = _pair(h=64, w=128)
    with torch.inference_mode():
        out = m.eval()(left, right, iters=6, test_mode=False)
    # 6 iterations with 4 mutual ones: 2 stereo-only predictions, then 4 (mono, stereo) pairs
    assert len(out.disp_preds) == 2 + 2 * 4
    assert out.disp.shape == (1, 1, 64, 128) and out.depth_mono.shape == (1, 1, 64, 128)


def test_custom_widths_are_refused_for_the_real_time_model():
    with pytest.raises(ValueError, match="accuracy model only"):
        rt_config("vits", head_dim=64)
    with pytest.raises(ValueError, match="divisible by 8"):
        monster_config("vits", stem_dims=(32, 44, 96, 192))


def test_the_variant_registry_has_a_class_for_every_name_a_config_may_give():
    from monsterpp.core.config import VARIANT_NAMES
    from monsterpp.models.factory import VARIANTS

    assert sorted(VARIANTS.names()) == sorted(VARIANT_NAMES)
    with pytest.raises(ValueError, match=r"variant must be one of \('monster', 'rt', 'mvs'\), got 'foo'"):
        monsterpp.MonsterConfig(variant="foo")
