"""Inference precision: the bf16 CPU mode stays close to float32 on the golden inputs, and bad names
are refused clearly; the fused ConvGRU equals the three-convolution cell."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from monsterpp import cli
from monsterpp.core.errors import InputError
from monsterpp.core.precision import autocast, channels_last_, check_precision
from monsterpp.inference.oneshot import predict
from monsterpp.layers import ConvGRU
from _support.parity import DATA, parity_model

# Measured on the golden inputs with the parity weights (README, "Speed and precision"): mean |bf16 - fp32|
# 0.042 px (max 0.18) for RT, 0.119 px (max 0.67) for MonSter++ ViT-S (mean disparities 79 and 142 px);
# the bounds leave room for other oneDNN kernels choosing another summation order.
BOUNDS = {"rt_vits_128x256": (0.08, 0.5), "monster_vits_128x256": (0.15, 1.0)}


def _model(case: str):
    g = np.load(DATA / f"{case}.npz")
    layout = f"{'rt' if str(g['variant']) == 'rt' else 'monster'}_{str(g['encoder'])}"
    return g, parity_model(layout, int(g["seed"]), max_disp=int(g["max_disp"]))


@pytest.mark.parametrize("case", sorted(BOUNDS))
def test_bf16_close_to_fp32_on_golden_inputs(case):
    g, model = _model(case)
    iters = int(g["iters"])
    fp32 = predict(model, g["left"], g["right"], iters=iters)
    bf16 = predict(model, g["left"], g["right"], iters=iters, precision="bf16")
    assert bf16.dtype == np.float32 and bf16.shape == fp32.shape == g["left"].shape[:2]
    if case.startswith("rt"):  # (the cheaper model) fp32 still gives the golden result after the bf16
        # call re-laid the weights out channels-last
        again = predict(model, g["left"], g["right"], iters=iters)
        np.testing.assert_allclose(again, g["disp"].squeeze(), atol=5e-2)
    diff = np.abs(bf16 - fp32)
    mean_tol, max_tol = BOUNDS[case]
    assert np.isfinite(bf16).all()
    assert diff.mean() < mean_tol and diff.max() < max_tol, (diff.mean(), diff.max())
    assert diff.mean() > 1e-4, "bf16 gave float32's exact result: autocast did not run"


def test_bad_precision_names_the_choices():
    with pytest.raises(InputError, match=r"precision must be one of fp32, bf16, got 'fp16'"):
        predict(torch.nn.Identity(), np.zeros((64, 64, 3), np.uint8), np.zeros((64, 64, 3), np.uint8),
                precision="fp16")
    with pytest.raises(InputError, match="precision must be one of"):
        check_precision(None)
    assert check_precision("bf16") == "bf16"


def test_cli_precision_reaches_predict(capsys, monkeypatch, tmp_path):
    from _support.io import FakeStereoModel, random_rgb
    from monsterpp.io.formats import read_pfm, write_image

    seen = []

    class Recorder(FakeStereoModel):
        def forward(self, left, right, **kw):
            seen.append((torch.is_autocast_enabled("cpu"), left.is_contiguous(memory_format=torch.channels_last)))
            return super().forward(left, right, **kw)

    load = lambda path, *, device, max_disp: Recorder(iters=4)  # noqa: E731
    weights = tmp_path / "w.pth"
    weights.write_bytes(b"unused")
    left = random_rgb(40, 70, 0)
    write_image(tmp_path / "l.png", left)
    for precision in ("bf16", "fp32"):
        rc = cli.main(["predict", "--weights", str(weights), "--left", str(tmp_path / "l.png"), "--right",
                       str(tmp_path / "l.png"), "--out", str(tmp_path / precision), "--precision", precision],
                      load_model=load)
        assert rc == 0
        assert read_pfm(tmp_path / precision / "l.pfm").dtype == np.float32
    assert seen == [(True, True), (False, False)]
    with pytest.raises(SystemExit) as e:
        cli.main(["predict", "--left", "a.png", "--right", "b.png", "--precision", "fp16"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--precision" in err and "invalid choice: 'fp16'" in err


@pytest.mark.parametrize("hidden,inputs", [(16, (8, 4)), (24, (12,))])
def test_fused_gru_equals_three_convolutions(hidden, inputs):
    torch.manual_seed(0)
    gru = ConvGRU(hidden, sum(inputs))
    h = torch.randn(2, hidden, 9, 13)
    ctx = [torch.randn(2, hidden, 9, 13) for _ in range(3)]
    xs = [torch.randn(2, c, 9, 13) for c in inputs]
    fused = gru(h, ctx, *xs)
    gru.fused = False
    plain = gru(h, ctx, *xs)
    torch.testing.assert_close(fused, plain, rtol=0, atol=1e-5)
    # Same parameters and state-dict keys either way, and gradients reach all three convolutions.
    assert sorted(gru.state_dict()) == sorted(f"conv{g}.{p}" for g in "zrq" for p in ("weight", "bias"))
    gru.fused = True
    gru(h, ctx, *xs).square().sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in gru.parameters())


def test_channels_last_keeps_values_and_autocast_fp32_is_a_no_op():
    conv = torch.nn.Conv2d(3, 4, 3)
    before = conv.weight.detach().clone()
    channels_last_(conv)
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(conv.weight.detach(), before)
    with autocast(torch.device("cpu"), "fp32"):
        assert not torch.is_autocast_enabled("cpu")
    with autocast(torch.device("cpu"), "bf16"):
        assert torch.is_autocast_enabled("cpu")


def test_bf16_on_a_cpu_without_native_bf16_warns_once_per_call_and_still_predicts(monkeypatch):
    """On AVX2-only CPUs oneDNN runs bf16 in slow reference kernels: predict says so and names the fix,
    and the result is still the bf16 result; fp32 never warns, nor does bf16 where it is native."""
    import warnings

    import monsterpp.core.precision as prec
    g, model = _model("rt_vits_128x256")
    iters = int(g["iters"])
    monkeypatch.setattr(prec, "bf16_is_native", lambda device: False)
    with pytest.warns(prec.SlowPrecisionWarning, match=r"no native bfloat16.*--precision fp32"):
        slow = predict(model, g["left"], g["right"], iters=iters, precision="bf16")
    assert np.abs(slow - g["disp"].squeeze()).mean() < BOUNDS["rt_vits_128x256"][0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", prec.SlowPrecisionWarning)
        predict(model, g["left"], g["right"], iters=iters, precision="fp32")
        monkeypatch.setattr(prec, "bf16_is_native", lambda device: True)
        predict(model, g["left"], g["right"], iters=iters, precision="bf16")


def test_bf16_is_native_follows_onednn_on_cpu(monkeypatch):
    import monsterpp.core.precision as prec
    assert prec.bf16_is_native("cpu") is bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    assert prec.warn_if_emulated("cpu", "fp32") is False
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: False, raising=False)
    with pytest.warns(prec.SlowPrecisionWarning, match="bf16 on cpu"):
        assert prec.warn_if_emulated("cpu", "bf16") is True


def test_cli_shows_the_slow_bf16_warning_as_one_line(capsys):
    import warnings

    from monsterpp.core.precision import SlowPrecisionWarning
    passed_on = []
    with warnings.catch_warnings():  # restores warnings.showwarning afterwards
        warnings.simplefilter("always")
        warnings.showwarning = lambda message, category, *a, **k: passed_on.append((category, str(message)))
        with cli.plain_warnings():
            warnings.warn("bf16 is slow here", SlowPrecisionWarning)
            warnings.warn("something else", UserWarning)
    assert capsys.readouterr().err == "monsterpp: warning: bf16 is slow here\n"
    assert passed_on == [(UserWarning, "something else")]  # other warnings keep the handler they had


def test_the_slow_bf16_warning_names_the_device_kind(monkeypatch):
    import monsterpp.core.precision as prec
    monkeypatch.setattr(prec, "bf16_is_native", lambda device: False)
    with pytest.warns(prec.SlowPrecisionWarning) as rec:
        prec.warn_if_emulated("cuda:1", "bf16")
    text = str(rec[0].message)
    assert text.startswith("bf16 on cuda:1: this device has no native bfloat16") and "CPU" not in text
    assert "train.precision=fp32" in text
