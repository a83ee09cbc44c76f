"""The training loss against values computed by hand on tiny tensors."""

import math

import pytest
import torch

from monsterpp.train.losses import disparity_metrics, sequence_loss, sequence_weights, valid_mask


def t(values):
    """(1, 1, 1, W) tensor from a list."""
    return torch.tensor(values, dtype=torch.float32).view(1, 1, 1, -1)


# gt 0, 1, 2, 200; valid 1, 1, 0, 1 -> with max_disp 192 only the first two pixels count.
GT = t([0.0, 1.0, 2.0, 200.0])
VALID = torch.tensor([[[1.0, 1.0, 0.0, 1.0]]])
P0 = t([1.0, 1.0, 1.0, 1.0])     # errors on the mask: 1, 0 -> mean 0.5
P1 = t([0.0, 3.0, 5.0, 5.0])     # errors: 0, 2 -> mean 1.0
INIT = t([0.5, 3.0, 9.0, 9.0])   # smooth L1 (beta 1): 0.5 * 0.5**2 = 0.125 and 2 - 0.5 = 1.5 -> mean 0.8125


def test_weights_by_hand():
    assert sequence_weights(3, 0.9, adjusted=False) == pytest.approx([0.81, 0.9, 1.0])
    # adjusted gamma: 0.9 ** (15 / (n - 1)); with n = 16 it is 0.9 itself
    assert sequence_weights(16, 0.9, adjusted=True) == pytest.approx([0.9 ** (15 - i) for i in range(16)])
    # official MonSter++ training: train_iters 22 -> 15 stereo + 7 (mono, stereo) pairs = 29 predictions;
    # the first always weighs gamma ** 15
    w = sequence_weights(29, 0.9, adjusted=True)
    assert len(w) == 29 and w[0] == pytest.approx(0.9 ** 15) and w[-1] == 1.0
    assert w[1] == pytest.approx(0.9 ** (15 * 27 / 28))
    assert sequence_weights(1, 0.9) == [1.0]


def test_valid_mask():
    m = valid_mask(GT, VALID, 192)
    assert m.shape == (1, 1, 1, 4)
    assert m.view(-1).tolist() == [True, True, False, False]
    assert valid_mask(GT, VALID, 300).view(-1).tolist() == [True, True, False, True]
    with pytest.raises(ValueError):
        valid_mask(GT, torch.ones(1, 1, 5), 192)


def test_rt_loss_by_hand():
    loss, metrics = sequence_loss([P0, P1], INIT, GT, VALID, variant="rt", gamma=0.9, max_disp=192)
    assert loss.item() == pytest.approx(0.8125 + 0.9 * 0.5 + 1.0 * 1.0, rel=1e-6)
    assert metrics["train/loss_init"].item() == pytest.approx(0.8125)
    assert metrics["train/epe"].item() == pytest.approx(1.0)      # last prediction: errors 0, 2
    assert metrics["train/1px"].item() == pytest.approx(0.5)      # fraction of pixels with error < 1 px
    assert metrics["train/3px"].item() == pytest.approx(1.0)
    assert metrics["train/5px"].item() == pytest.approx(1.0)


def test_monster_loss_uses_adjusted_gamma():
    loss, _ = sequence_loss([P0, P1], INIT, GT, VALID, variant="monster", gamma=0.9, max_disp=192)
    # n = 2: adjusted gamma 0.9 ** 15, so the first prediction weighs 0.9 ** 15
    assert loss.item() == pytest.approx(0.8125 + 0.9 ** 15 * 0.5 + 1.0, rel=1e-6)
    # valid given as (B, 1, H, W) bool works the same
    loss2, _ = sequence_loss([P0, P1], INIT, GT, VALID.bool().unsqueeze(1), variant="monster", max_disp=192)
    assert loss2.item() == pytest.approx(loss.item())


def test_max_disp_cap_and_nan_predictions():
    # with a cap of 300 the 200 px pixel counts too
    loss, m = sequence_loss([P1], None, GT, VALID, variant="rt", max_disp=300)
    assert loss.item() == pytest.approx((0 + 2 + 195) / 3)
    assert m["train/epe"].item() == pytest.approx(197 / 3)
    # a NaN in a prediction drops that pixel from that prediction's term only
    pnan = t([float("nan"), 3.0, 0.0, 0.0])
    loss, _ = sequence_loss([pnan, P1], None, GT, VALID, variant="rt", max_disp=192)
    assert loss.item() == pytest.approx(0.9 * 2.0 + 1.0)


def test_gradients_reach_every_prediction():
    preds = [P0.clone().requires_grad_(), P1.clone().requires_grad_()]
    init = INIT.clone().requires_grad_()
    loss, _ = sequence_loss(preds, init, GT, VALID, variant="rt", max_disp=192)
    loss.backward()
    # d/dp of w * mean |p - gt| over 2 pixels = w * sign / 2 on the masked pixels, 0 elsewhere
    assert preds[0].grad.view(-1).tolist() == pytest.approx([0.45, 0.0, 0.0, 0.0])
    assert preds[1].grad.view(-1).tolist() == pytest.approx([0.0, 0.5, 0.0, 0.0])
    # smooth L1: d = x - gt within |x - gt| < 1, else sign; mean over 2
    assert init.grad.view(-1).tolist() == pytest.approx([0.25, 0.5, 0.0, 0.0])


def test_no_valid_pixel_gives_zero_not_nan():
    p = P0.clone().requires_grad_()
    loss, m = sequence_loss([p], INIT, GT, torch.zeros(1, 1, 4), variant="rt")
    assert loss.item() == 0.0 and math.isfinite(loss.item())
    loss.backward()
    assert p.grad is not None and torch.all(p.grad == 0)
    assert m["train/epe"].item() == 0.0


def test_shape_checks():
    with pytest.raises(ValueError):
        sequence_loss([t([1.0, 2.0])], None, GT, VALID)
    with pytest.raises(ValueError):
        sequence_loss([], None, GT, VALID)
    with pytest.raises(ValueError):
        sequence_loss([P0], None, GT, VALID, variant="other")


def test_metrics_prefix_and_half_precision_predictions():
    m = disparity_metrics(P1.half(), GT, valid_mask(GT, VALID, 192), prefix="val/")
    assert set(m) == {"val/epe", "val/1px", "val/3px", "val/5px"}
    loss, _ = sequence_loss([P0.bfloat16(), P1.bfloat16()], INIT.bfloat16(), GT, VALID, variant="rt", max_disp=192)
    assert loss.dtype == torch.float32
    assert loss.item() == pytest.approx(2.2625, rel=1e-6)


def test_mono_ssi_loss_is_scale_and_shift_invariant_and_masked():
    from monsterpp.train.losses import mono_ssi_loss
    g = torch.Generator().manual_seed(0)
    gt = torch.rand(2, 1, 16, 24, generator=g) * 40 + 5
    valid = torch.ones(2, 16, 24)
    assert mono_ssi_loss(gt * 0.01 + 3.0, gt, valid).item() < 1e-5      # affine copy: no loss
    noise = torch.rand(2, 1, 16, 24, generator=g)
    bad = mono_ssi_loss(noise, gt, valid).item()
    assert bad > 0.5                                                     # unrelated map: large loss
    # pixels outside the mask do not count, however wrong they are
    pred = gt.clone()
    pred[..., :, :8] = 1e4
    valid[..., :, :8] = 0
    assert mono_ssi_loss(pred, gt, valid).item() < 1e-5
    # a lower-resolution prediction is resized to the GT (RT's half-resolution monocular map)
    ramp = torch.linspace(5, 60, 24).expand(2, 1, 16, 24).contiguous()
    half = torch.nn.functional.interpolate(ramp, scale_factor=0.5, mode="bilinear", align_corners=False)
    assert mono_ssi_loss(half, ramp, torch.ones(2, 16, 24)).item() < 0.1
    # the loss reaches the prediction
    p = noise.clone().requires_grad_()
    mono_ssi_loss(p, gt, torch.ones(2, 16, 24)).backward()
    assert p.grad is not None and p.grad.abs().sum() > 0
