"""The monocular output for users: ``predict(..., mono=True)``, its named result, ``--save-mono``, the app."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import monsterpp
from _support.cli import one_error, run_cli
from monsterpp.core.config import tiny_config
from monsterpp.core.errors import InputError
from monsterpp.inference.results import StereoResult
from monsterpp.io.formats import read_pfm, write_image
from monsterpp.models.common import normalize_image
from monsterpp.models.factory import build_model
from monsterpp.mono import align_scale_shift

H, W = 64, 96
BASELINE = {"mono": "none", "feature_sharing": False, "fusion": "none", "mono_update": "none"}


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(tiny_config()).eval()


def _pair(seed=0, h=H, w=W):
    g = np.random.default_rng(seed)
    left = (g.random((h, w, 3)) * 255).astype(np.uint8)
    return left, np.ascontiguousarray(np.roll(left, -4, axis=1))


def test_the_monocular_maps_are_the_priors_and_their_global_fit(model):
    left, right = _pair()
    res = monsterpp.predict(model, left, right, mono=True)
    assert isinstance(res, StereoResult) and res.confidence is None
    assert res.disparity.shape == res.mono.shape == res.mono_disparity.shape == (H, W)
    assert all(a.dtype == np.float32 for a in (res.disparity, res.mono, res.mono_disparity))
    np.testing.assert_allclose(res.disparity, monsterpp.predict(model, left, right), atol=1e-5)
    x = torch.from_numpy(left).permute(2, 0, 1)[None].float()
    with torch.inference_mode():
        depth = F.interpolate(model.mono.depth(normalize_image(x)), size=(H, W), mode="bilinear", align_corners=False)
        aligned = align_scale_shift(depth, torch.from_numpy(res.disparity)[None, None])
    np.testing.assert_allclose(res.mono, depth[0, 0].numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(res.mono_disparity, aligned[0, 0].numpy(), rtol=1e-4, atol=1e-4)
    # Aligned: in the disparity's units, unlike the raw map.
    assert abs(np.median(res.mono_disparity) - np.median(res.disparity)) < abs(np.median(res.mono) - np.median(res.disparity))


def test_the_prior_runs_once_per_pair(model):
    """The monocular output is the map the model's own first stage computed: one prior pass (both views
    in one batch), not a second one on the left view."""
    left, right = _pair(seed=4)
    batches = []
    hook = model.mono.encoder.patch_embed.register_forward_hook(lambda m, i, o: batches.append(i[0].shape[0]))
    try:
        res = monsterpp.predict(model, left, right, mono=True)
        plain = monsterpp.predict(model, left, right)
    finally:
        hook.remove()
    assert batches == [2, 2]  # left and right together, once per call, with or without `mono`
    np.testing.assert_allclose(res.disparity, plain, atol=1e-5)


def test_the_result_is_still_the_pair_it_was(model):
    left, right = _pair(seed=1)
    res = monsterpp.predict(model, left, right, confidence=True)
    disp, conf = res  # today's form
    assert isinstance(res, tuple) and len(res) == 2 and res[0] is res.disparity and res[1] is res.confidence
    assert disp.shape == conf.shape == (H, W) and res.mono is None and res.mono_disparity is None
    both = monsterpp.predict(model, left, right, confidence=True, mono=True)
    np.testing.assert_allclose(both.confidence, conf, atol=1e-6)
    again = pickle.loads(pickle.dumps(both))
    assert isinstance(again, StereoResult) and np.array_equal(again.mono, both.mono)
    assert repr(both) == ("StereoResult(disparity=array(64, 96), confidence=array(64, 96), mono=array(64, 96), "
                          "mono_disparity=array(64, 96))")


def test_batches_keep_their_axis(model):
    (l1, r1), (l2, r2) = _pair(seed=2), _pair(seed=3)
    batch = [torch.from_numpy(np.stack(v)).permute(0, 3, 1, 2) for v in ((l1, l2), (r1, r2))]
    res = monsterpp.predict(model, *batch, mono=True)
    assert res.mono.shape == res.mono_disparity.shape == (2, H, W)
    one = monsterpp.predict(model, l2, r2, mono=True)
    np.testing.assert_allclose(res.mono_disparity[1], one.mono_disparity, rtol=1e-3, atol=1e-3)


def test_in_strips_each_strip_is_aligned(model):
    left, right = _pair(seed=4, h=128)
    res = monsterpp.predict(model, left, right, mono=True, strip_rows=64, strip_overlap=32)
    assert np.array_equal(res.mono, res.mono_disparity)  # the strips' relative maps have no common scale
    whole = monsterpp.predict(model, left, right, mono=True)
    assert not np.array_equal(whole.mono, whole.mono_disparity)
    assert np.isfinite(res.mono_disparity).all()


def test_a_model_without_a_monocular_branch_says_so():
    baseline = build_model(tiny_config(**BASELINE)).eval()
    left, right = _pair()
    with pytest.raises(InputError, match=r"MonSter has no monocular branch, so there is no monocular output "
                                         r"\(`mono`\): its config has mono='none'"):
        monsterpp.predict(baseline, left, right, mono=True)


def test_save_mono_writes_the_maps(capsys, model, tmp_path):
    left, right = _pair(seed=5)
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", right)
    out = tmp_path / "out"
    (tmp_path / "w.pth").write_bytes(b"")  # the injected loader returns the model
    rc, _, err = run_cli(capsys, lambda *a, **k: model, "predict", "--weights", tmp_path / "w.pth", "--left", tmp_path / "l.png",
                         "--right", tmp_path / "r.png", "--out", out, "--save-mono")
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["l.pfm", "l.png", "l_color.png", "l_mono.pfm", "l_mono_color.png", "l_mono_disp.pfm"]
    res = monsterpp.predict(model, left, right, mono=True)
    np.testing.assert_allclose(read_pfm(out / "l_mono.pfm"), res.mono, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(read_pfm(out / "l_mono_disp.pfm"), res.mono_disparity, rtol=1e-4, atol=1e-4)


def test_save_mono_is_refused_for_bags(capsys, tmp_path):
    rc, _, err = run_cli(capsys, None, "predict", "--bag", tmp_path / "x.bag", "--left-topic", "/l", "--right-topic",
                         "/r", "--save-mono")
    assert rc == 2 and "--save-mono applies to image pairs and videos" in one_error(err)


def test_the_app_shows_the_monocular_branch(model, tmp_path):
    from monsterpp.app import estimate

    left, right = _pair(seed=6)
    res = estimate(model, left, right, out_dir=str(tmp_path))
    assert res.mono_image is not None and res.mono_image.shape == (H, W, 3)
    names = {p.name for p in tmp_path.iterdir()}
    assert {"mono.pfm", "mono_disparity.pfm", "mono_color.png"} <= names
    want = monsterpp.predict(model, left, right, confidence=True, mono=True)
    np.testing.assert_allclose(read_pfm(tmp_path / "mono_disparity.pfm"), want.mono_disparity, rtol=1e-4, atol=1e-4)


def test_video_writes_the_monocular_video_and_frames(capsys, model, tmp_path):
    pytest.importorskip("av", reason="video support needs PyAV (pip install av)")
    from monsterpp.io.video import read_video_frames

    (tmp_path / "L").mkdir()
    (tmp_path / "R").mkdir()
    pairs = [_pair(seed=10 + t) for t in range(2)]
    for t, (left, right) in enumerate(pairs):
        write_image(tmp_path / "L" / f"{t:04d}.png", left)
        write_image(tmp_path / "R" / f"{t:04d}.png", right)
    (tmp_path / "w.pth").write_bytes(b"")
    rc, out, err = run_cli(capsys, lambda *a, **k: model, "predict", "--weights", tmp_path / "w.pth", "--video",
                           tmp_path / "L", tmp_path / "R", "--out", tmp_path / "out", "--save-frames", "--save-mono",
                           "--disp-range", "0", "20")
    assert rc == 0, err
    assert f"the monocular branch's to {tmp_path / 'out' / 'L_mono.mp4'}" in out
    frames = list(read_video_frames(tmp_path / "out" / "L_mono.mp4"))
    assert len(frames) == 2 and frames[0].shape == (H, W, 3)
    for t, (left, right) in enumerate(pairs):  # each frame aligned to its own disparity
        want = monsterpp.predict(model, left, right, mono=True)
        np.testing.assert_allclose(read_pfm(tmp_path / "out" / "L_frames" / f"{t:06d}_mono_disp.pfm"),
                                   want.mono_disparity, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(read_pfm(tmp_path / "out" / "L_frames" / f"{t:06d}_mono.pfm"), want.mono,
                                   rtol=1e-5, atol=1e-5)
