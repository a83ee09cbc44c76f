"""Per-pixel confidence: the factors by hand, the models' contract, and that it ranks errors."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from monsterpp.core.config import rt_config, tiny_config
from monsterpp.core.errors import InputError
from monsterpp.eval.sparsification import sparsification_auc, sparsification_curve, sparsification_report
from monsterpp.inference.oneshot import predict
from monsterpp.models.confidence import agreement, left_right_consistency, volume_mass
from monsterpp.models.factory import build_model


# ----------------------------------------------------------------------------- sparsification by hand
def test_sparsification_curve_and_auc_by_hand():
    err = np.array([[0.0, 1.0], [2.0, 3.0]])
    perfect = np.array([[4.0, 3.0], [2.0, 1.0]])
    f, curve = sparsification_curve(err, perfect, steps=4)
    np.testing.assert_allclose(f, [0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(curve, [0.0, 0.5, 1.0, 1.5])          # means of the 1, 2, 3, 4 most trusted
    assert sparsification_auc(err, perfect, steps=4) == pytest.approx(0.75)
    assert sparsification_auc(err, -perfect, steps=4) == pytest.approx((3 + 2.5 + 2 + 1.5) / 4)
    rep = sparsification_report(err, perfect, steps=4)
    assert rep == pytest.approx({"auc": 0.75, "random": 1.5, "oracle": 0.75, "mean": 1.5})
    # 3 pixels, 2 steps: ceil(1.5) = 2 then 3 pixels kept
    assert sparsification_auc(np.array([0.0, 3.0, 6.0]), np.array([3.0, 2.0, 1.0]), steps=2) == pytest.approx(
        (1.5 + 3.0) / 2)
    # ties keep row-major order; invalid pixels and non-finite errors are left out
    assert sparsification_auc(np.array([3.0, 0.0]), np.array([1.0, 1.0]), steps=2) == pytest.approx((3 + 1.5) / 2)
    valid = np.array([[True, False], [True, True]])
    assert sparsification_auc(err, perfect, valid, steps=3) == pytest.approx((0 + 1.0 + 5 / 3) / 3)
    with pytest.raises(ValueError, match="differ in shape"):
        sparsification_auc(err, perfect[0])
    with pytest.raises(ValueError, match="no valid pixels"):
        sparsification_auc(err, perfect, np.zeros((2, 2), bool))


# ----------------------------------------------------------------------------- factors by hand
def test_volume_mass_by_hand():
    # one 1/4-resolution cell holding hypotheses 0..3 with probabilities 0.1 0.6 0.2 0.1; bins are
    # [k - 1/2, k + 1/2], the window +-1 hypothesis around disp / 4
    prob = torch.tensor([0.1, 0.6, 0.2, 0.1]).view(1, 4, 1, 1)
    for d, want in ((4.0, 0.05 + 0.6 + 0.1), (6.0, 0.6 + 0.2), (0.0, 0.1 + 0.3), (12.0, 0.1 + 0.1), (100.0, 0.0)):
        got = volume_mass(prob, torch.full((1, 1, 4, 4), d), scale=4)
        assert got.shape == (1, 1, 4, 4)
        torch.testing.assert_close(got, torch.full((1, 1, 4, 4), want), atol=1e-6, rtol=0)
    # each full-resolution pixel reads its own cell: 2x2 cells, peaks at different hypotheses
    prob = torch.zeros(1, 3, 2, 2)
    prob[0, 0, 0, 0] = prob[0, 1, 0, 1] = prob[0, 2, 1, 0] = 1.0
    prob[0, :, 1, 1] = 1.0 / 3
    got = volume_mass(prob, torch.zeros(1, 1, 4, 4), scale=2, radius=0.5)[0, 0]
    want = torch.tensor([[1.0, 0.0], [0.0, 1 / 3]]).repeat_interleave(2, 0).repeat_interleave(2, 1)
    torch.testing.assert_close(got, want, atol=1e-6, rtol=0)


def test_agreement_and_left_right_check_by_hand():
    a = torch.zeros(1, 1, 2, 3)
    torch.testing.assert_close(agreement(a, a + 2.0, tau=2.0), torch.full_like(a, np.exp(-1.0)))
    left = torch.full((1, 1, 3, 8), 2.0)
    c = left_right_consistency(left, torch.full_like(left, 2.0))
    assert torch.equal(c[..., :2], torch.zeros(1, 1, 3, 2))       # matches left of the right image
    assert torch.equal(c[..., 2:], torch.ones(1, 1, 3, 6))
    c = left_right_consistency(left, torch.full_like(left, 3.0), tau=1.0)
    torch.testing.assert_close(c[..., 2:], torch.full((1, 1, 3, 6), np.exp(-1.0)))


def test_the_left_right_check_of_numpy_arrays_equals_the_tensors_one():
    """The graph runtimes' check: the same linear read along each row and the same border. grid_sample's
    round trip through normalised coordinates moves the read by ~1e-5 px in float32; the numpy read is exact."""
    g = torch.Generator().manual_seed(5)
    left = torch.rand(2, 1, 12, 40, generator=g) * 14.0
    right = torch.rand(2, 1, 12, 40, generator=g) * 14.0
    want = left_right_consistency(left, right).numpy()
    got = left_right_consistency(left.numpy(), right.numpy())
    assert isinstance(got, np.ndarray) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, atol=5e-5)
    assert (got == 0).sum() == (want == 0).sum() > 0  # the same pixels fall outside the right image


# ----------------------------------------------------------------------------- the models' contract
@pytest.mark.parametrize("variant", ["rt", "monster"])
def test_models_return_confidence_without_changing_the_disparity(variant):
    torch.manual_seed(0)
    model = build_model(rt_config("vits") if variant == "rt" else tiny_config()).eval()
    g = torch.Generator().manual_seed(3)
    left = torch.rand(1, 3, 64, 64, generator=g) * 255
    right = torch.roll(left, shifts=-4, dims=-1)
    kw = {} if variant == "rt" else {"iters": 1}
    with torch.inference_mode():
        plain = model(left, right, **kw)
        disp, conf = model(left, right, return_confidence=True, **kw)
    assert torch.equal(plain, disp)  # the default path is untouched
    assert conf.shape == disp.shape == (1, 1, 64, 64) and conf.dtype == torch.float32
    assert bool(((conf >= 0) & (conf <= 1)).all()) and bool(torch.isfinite(conf).all())
    with pytest.raises(InputError, match="return_confidence=True needs test_mode=True"):
        model(left, right, test_mode=False, return_confidence=True, **kw)
    if variant == "rt":  # through predict: padding (50x60 -> 64x64) and cropping apply to both maps
        lnp = left[0, :, :50, :60].permute(1, 2, 0).to(torch.uint8).numpy()
        rnp = right[0, :, :50, :60].permute(1, 2, 0).to(torch.uint8).numpy()
        d, c = predict(model, lnp, rnp, confidence=True)
        assert d.shape == c.shape == (50, 60) and d.dtype == c.dtype == np.float32
        np.testing.assert_array_equal(d, predict(model, lnp, rnp))


# ----------------------------------------------------------------------------- confidence ranks errors
class SADMatcher(torch.nn.Module):
    """A stereo 'model' with the models' confidence contract whose behaviour a test controls:
    soft-argmin over a softmax of box-filtered absolute differences, and :func:`volume_mass` of that
    distribution as confidence (the models' volume factor, on a volume we understand)."""

    supports_confidence = True

    def __init__(self, max_disp: int = 24) -> None:
        super().__init__()
        self.config = SimpleNamespace(iters=1, max_disp=max_disp)
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, return_confidence=False):
        gl, gr = left.mean(1, keepdim=True), right.mean(1, keepdim=True)
        w = left.shape[-1]
        costs = [F.avg_pool2d((gl - F.pad(gr, (d, 0, 0, 0), mode="replicate")[..., :w]).abs(), 5, 1, 2,
                              count_include_pad=False) for d in range(self.config.max_disp)]
        prob = F.softmax(-torch.cat(costs, 1) / 2.0, dim=1)
        disp = (prob * torch.arange(self.config.max_disp, dtype=prob.dtype).view(1, -1, 1, 1)).sum(1, keepdim=True)
        return (disp, volume_mass(prob, disp, scale=1)) if return_confidence else disp


def _half_textured_pair(h=32, w=96, d=3, seed=0):
    rng = np.random.default_rng(seed)
    tex = rng.integers(0, 256, (h, w + d, 3)).astype(np.uint8)
    tex[:, (w + d) // 2:] = 128          # right half: no texture, matching is ambiguous there
    return np.ascontiguousarray(tex[:, :w]), np.ascontiguousarray(tex[:, d:]), d   # right[x - d] = left[x]


def test_confidence_ranks_errors_and_left_right_check_flags_occlusions():
    left, right, d = _half_textured_pair()
    model = SADMatcher()
    disp, conf = predict(model, left, right, confidence=True)
    assert disp.shape == conf.shape == left.shape[:2]
    err = np.abs(disp - d)
    rep = sparsification_report(err, conf)
    assert rep["mean"] > 3.0                                   # the flat half is badly wrong ...
    assert rep["auc"] < 0.5 * rep["random"]                    # ... and the confidence knows where
    assert conf[:, 10:40].mean() > 0.9 > 0.3 > conf[:, 60:].mean()
    _, conf_lr = predict(model, left, right, lr_check=True)
    assert conf_lr[:, :d].mean() < 0.1 < 0.8 < conf_lr[:, 10:40].mean()   # the band seen by the left camera only
    assert np.all(conf_lr <= conf + 1e-6)


def test_predict_confidence_refuses_models_without_it():
    class Plain(torch.nn.Module):
        config = SimpleNamespace(iters=1, max_disp=32)

        def forward(self, left, right, iters=None, test_mode=True, max_disp=None):
            return left[:, :1]

    with pytest.raises(InputError, match="Plain does not compute a confidence"):
        predict(Plain(), np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32, 3), np.uint8), confidence=True)
