"""The loss without labels: photometric reconstruction, the visibility mask, smoothness, pseudo-labels."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from monsterpp.refine.warp import disp_warp
from monsterpp.train.config import DEFAULTS
from monsterpp.train.unsupervised import (UnsupervisedWeights, objective, photometric_error, proxy_error, smoothness,
                                          unsupervised_loss, visible_mask)


def _textured_pair(d: float, h: int = 32, w: int = 96, seed: int = 0):
    """A smooth random texture and its right view for a constant disparity ``d`` (right(x) = left(x + d))."""
    rng = np.random.default_rng(seed)
    base = rng.random((h, w + 32))
    import cv2
    base = cv2.GaussianBlur(base, (0, 0), 1.5)
    base = (base - base.min()) / (base.max() - base.min()) * 255
    xs = np.arange(w + 32, dtype=np.float64)
    left = base[:, :w]
    right = np.stack([np.interp(np.arange(w) + d, xs, row) for row in base])
    to_t = lambda a: torch.from_numpy(np.repeat(a[None, None], 3, 1).astype(np.float32))  # noqa: E731
    return to_t(left), to_t(right)


def test_the_exact_warp_samples_at_x_minus_d_and_the_models_warp_keeps_the_official_offset():
    img = torch.arange(16, dtype=torch.float32).view(1, 1, 1, 16).expand(1, 1, 4, 16).contiguous()
    d = torch.full((1, 1, 4, 16), 3.0)
    exact = disp_warp(img, d, exact=True)
    assert torch.allclose(exact[0, 0, 0, 3:], img[0, 0, 0, :-3])
    official = disp_warp(img, d)
    assert not torch.allclose(official[0, 0, 0, 3:], img[0, 0, 0, :-3])  # the models keep the released sampling


def test_the_photometric_error_is_lowest_at_the_true_disparity():
    left, right = _textured_pair(5.0)
    errors = []
    for d in np.arange(3.0, 7.01, 0.25):
        disp = torch.full((1, 1) + left.shape[-2:], float(d))
        mask = visible_mask(disp)
        errors.append(float(photometric_error(left, right, disp)[mask].mean()))
    best = np.arange(3.0, 7.01, 0.25)[int(np.argmin(errors))]
    assert best == 5.0
    assert errors[0] > 4 * min(errors)


def test_the_visibility_mask_hides_the_background_beside_a_nearer_surface_and_the_border():
    w = 64
    d = torch.full((1, 1, 2, w), 2.0)
    d[..., 30:40] = 10.0  # a near bar: its left edge hides 8 background pixels (10 - 2) from the right camera
    seen = visible_mask(d, margin=0.0)[0, 0, 0].numpy()
    assert not seen[:2].any()            # x - d < 0: out of the right view
    assert seen[2:22].all()
    assert not seen[22:30].any()         # hidden behind the bar in the right view
    assert seen[30:].all()
    # the margin spares the pixel whose match the bar's edge lands on exactly
    assert visible_mask(d)[0, 0, 0].numpy().tolist() == seen.tolist()[:22] + [True] + seen.tolist()[23:]
    d[0, 0, 0, 5] = float("nan")
    assert not visible_mask(d)[0, 0, 0, 5]


def test_second_order_smoothness_leaves_a_slant_alone_and_image_edges_excuse_a_step():
    h, w = 16, 32
    slant = torch.linspace(4, 20, w).view(1, 1, 1, w).expand(1, 1, h, w).contiguous()
    flat_img = torch.full((1, 3, h, w), 100.0)
    assert float(smoothness(slant, flat_img, order=2)) < 1e-6
    assert float(smoothness(slant, flat_img, order=1)) > 1e-3
    step = torch.full((1, 1, h, w), 5.0)
    step[..., w // 2:] = 15.0
    edge_img = flat_img.clone()
    edge_img[..., w // 2:] = 200.0
    assert float(smoothness(step, edge_img, order=1)) < 0.05 * float(smoothness(step, flat_img, order=1))


def test_pseudo_labels_count_only_where_there_are_some():
    disp = torch.full((1, 1, 4, 4), 3.0)
    proxy = torch.full((1, 1, 4, 4), float("nan"))
    proxy[..., 0, 0] = 7.0
    err, mask = proxy_error(disp, proxy)
    assert int(mask.sum()) == 1 and float(err[mask]) == pytest.approx(3.5)  # smooth-L1 of 4 px, beta 1


def test_the_loss_pulls_a_prediction_towards_the_true_disparity():
    left, right = _textured_pair(5.0, seed=3)
    w = UnsupervisedWeights(smooth=0.0, proxy=0.0)
    value = torch.tensor(6.5, requires_grad=True)
    opt = torch.optim.Adam([value], lr=0.05)
    start = None
    for _ in range(100):
        disp = value.expand((1, 1) + left.shape[-2:])
        loss, metrics = unsupervised_loss([disp], None, left, right, None, w)
        start = float(loss.detach()) if start is None else start
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.5 * start
    assert abs(float(value.detach()) - 5.0) < 0.1
    assert set(metrics) == {"train/loss_photo", "train/loss_smooth", "train/loss_proxy", "train/visible",
                            "train/objective"}


def test_the_sequence_weighs_the_last_prediction_most_and_the_objective_is_its_total():
    left, right = _textured_pair(4.0, seed=5)
    good = torch.full((1, 1) + left.shape[-2:], 4.0)
    bad = torch.full_like(good, 8.0)
    w = UnsupervisedWeights()
    bad_last, _ = unsupervised_loss([good, bad], None, left, right, None, w, adjusted=False)
    good_last, m = unsupervised_loss([bad, good], None, left, right, None, w, adjusted=False)
    assert float(good_last) < float(bad_last)
    assert float(m["train/objective"]) == pytest.approx(float(objective(good, left, right, None, w)["objective"]))
    with pytest.raises(ValueError, match="does not match"):
        unsupervised_loss([good], None, left[..., :-1], right, None, w)


def test_the_config_defaults_are_the_weights_defaults_and_bad_weights_are_refused():
    assert UnsupervisedWeights.from_config(DEFAULTS["loss"]) == UnsupervisedWeights()
    with pytest.raises(ValueError, match="smooth_order"):
        UnsupervisedWeights.from_config(dict(DEFAULTS["loss"], smooth_order=3))
    with pytest.raises(ValueError, match="not all of them 0"):
        UnsupervisedWeights.from_config(dict(DEFAULTS["loss"], photometric_weight=0, smooth_weight=0, proxy_weight=0))


class _Unlabelled:
    unlabelled = True

    def __len__(self):
        return 2

    def __getitem__(self, i):
        left = np.full((8, 12, 3), 10.0 * i, np.float32)
        return {"left": left, "right": left, "proxy": np.full((8, 12), 3.0, np.float32)}


class _Labelled:
    def __len__(self):
        return 2

    def __getitem__(self, i):
        left = np.full((8, 12, 3), 50.0, np.float32)
        return {"left": left, "right": left, "disp": np.full((8, 12), 5.0, np.float32),
                "valid": np.ones((8, 12), bool)}


def test_a_rehearsal_mixture_collates_and_its_supervised_term_sees_only_the_labelled_samples():
    from types import SimpleNamespace

    from torch.utils.data import default_collate

    from monsterpp.train.data import TrainDataset
    from monsterpp.train.stereo import forward_unsupervised

    data = TrainDataset([(_Unlabelled(), 1), (_Labelled(), 1)], [None, None])
    frame, scene = data[0], data[2]
    assert torch.isnan(scene["proxy"]).all() and (frame["valid"] == 0).all() and (frame["disp"] == 0).all()
    batch = default_collate([frame, scene])
    assert batch["disp"].shape == (2, 1, 8, 12) and batch["valid"].shape == (2, 8, 12)

    pred = torch.full((2, 1, 8, 12), 4.0)  # 1 px off the labelled sample's 5 px; 1 px off the proxy's 3 px
    model = lambda left, right, iters, test_mode: SimpleNamespace(disp_preds=[pred], init_disp=None)  # noqa: E731
    cfg = {"train": {"train_iters": 1}, "model": {"max_disp": 192}, "loss": dict(DEFAULTS["loss"])}
    run = lambda: forward_unsupervised(model, batch, cfg, torch.device("cpu"), "monster", torch.no_grad, False)  # noqa: E731
    base, metrics, _ = run()
    assert "train/loss_rehearse" not in metrics  # rehearse_weight 0 by default
    cfg["loss"]["rehearse_weight"] = 2.0
    loss, metrics, _ = run()
    # mean |error| over the labelled sample's pixels only (the frame's zero labels are not valid): 1 px
    assert metrics["train/loss_rehearse"].item() == pytest.approx(1.0)
    assert (loss - base).item() == pytest.approx(2.0)
