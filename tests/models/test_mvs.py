"""MonSter++ MVS: forward contract (shapes, outputs, errors), batching, configs, checkpoints."""

import numpy as np
import pytest
import torch

import monsterpp
from monsterpp.core.config import mvs_config, mvs_tiny_config, tiny_config
from monsterpp.core.errors import CheckpointError, InputError
from monsterpp.data.multiview import render_mvs_sample
from monsterpp.models import MonSter, MonSterMVS, MVSOutput
from monsterpp.models.checkpoints import save_model
from monsterpp.models.factory import build_model, convert_checkpoint, load_model


def _views(n=3, h=64, w=64, seed=4):
    s = render_mvs_sample(h, w, seed=seed, n_views=n)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None]  # noqa: E731
    return (t(s["images"]).permute(0, 1, 4, 2, 3).float(), t(s["intrinsics"]), t(s["poses"]),
            t(s["depth_range"]))


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return monsterpp.create_model("monsterpp_mvs_tiny").eval()


@pytest.mark.parametrize("n", [2, 3])
def test_forward_outputs_for_two_and_three_views(model, n):
    imgs, K, P, rng = _views(n)
    with torch.inference_mode():
        depth, conf = model(imgs, K, P, rng, iters=5, return_confidence=True)
        out = model(imgs, K, P, rng, iters=5, test_mode=False)
    assert depth.shape == conf.shape == (1, 1, 64, 64)
    assert torch.isfinite(depth).all() and (depth > 0).all()
    assert conf.min() >= 0 and conf.max() <= 1
    assert isinstance(out, MVSOutput)
    # 5 iterations, the last 4 mutual: 1 matching-only prediction, then 4 (monocular, matching) pairs
    assert len(out.depth_preds) == 1 + 2 * 4
    assert all(p.shape == (1, 1, 64, 64) and (p > 0).all() for p in out.depth_preds)
    assert out.init_depth.shape == out.depth_mono.shape == (1, 1, 64, 64)
    assert torch.allclose(out.depth, out.depth_preds[-1]) and torch.allclose(out.depth, depth, rtol=1e-4)


def test_batch_equals_single_and_sources_stay_with_their_sample(model):
    a, b = _views(3, seed=5), _views(3, seed=6)
    both = [torch.cat(x, 0) for x in zip(a, b)]
    with torch.inference_mode():
        batched = model(*both, iters=4)
        single = model(*b, iters=4)
    assert batched.shape == (2, 1, 64, 64)
    assert torch.allclose(batched[1:], single, rtol=1e-3, atol=1e-3)


def test_input_errors_name_the_problem(model):
    imgs, K, P, rng = _views(2)
    cases = [
        ((imgs[0], K, P, rng), r"images of shape \(B, N, 3, H, W\).*got \(2, 3, 64, 64\)"),
        ((imgs[:, :1], K[:, :1], P[:, :1], rng), r"at least one source view \(N >= 2\), got N=1"),
        ((imgs[..., :48], K, P, rng), "multiples of 32.*got 64x48"),
        ((imgs, K[:, :1], P, rng), r"intrinsics must be \(B, N, 3, 3\) = \(1, 2, 3, 3\).*got \(1, 1, 3, 3\)"),
        ((imgs, K, P[..., :3, :], rng), r"poses must be \(B, N, 4, 4\)"),
        ((imgs, K, P, rng[0]), r"depth_range must be \(B, 2\)"),
        ((imgs, K, P, torch.tensor([[0.0, 10.0]])), "positive and finite"),
        ((imgs, K, P, torch.tensor([[5.0, 2.0]])), "d_min < d_max"),
    ]
    for args, match in cases:
        with pytest.raises(InputError, match=match):
            model(*args)
    with pytest.raises(InputError, match="iters must be >= 1"):
        model(imgs, K, P, rng, iters=0)


def test_configs_registry_and_validation():
    for enc in ("vits", "vitb", "vitl", "vitg"):
        c = monsterpp.model_config(f"monsterpp_mvs_{enc}")
        assert c.variant == "mvs" and c.encoder == enc and c.num_depths == 96
    tiny, stereo_tiny = mvs_tiny_config(), tiny_config()
    assert tiny.num_depths == 48 and tiny.encoder == "vitt"
    for f in ("hidden_dims", "stem_dims", "feat_dims", "motion_dim", "head_dim", "refine_dim", "mutual_iters"):
        assert getattr(tiny, f) == getattr(stereo_tiny, f)
    with pytest.raises(ValueError, match="num_depths must be a positive multiple of 8"):
        mvs_config("vits", num_depths=20)
    with pytest.raises(ValueError, match="one lookup radius"):
        mvs_config("vits", corr_radius=(2, 2, 4))
    assert monsterpp.MonsterConfig.from_dict(tiny.to_dict()) == tiny


def test_same_parameters_as_the_stereo_model():
    mvs = build_model(mvs_tiny_config()).state_dict()
    stereo = build_model(tiny_config()).state_dict()
    assert isinstance(build_model(mvs_tiny_config()), MonSterMVS)
    assert {k: v.shape for k, v in mvs.items()} == {k: v.shape for k, v in stereo.items()}


def test_save_load_round_trip_and_variant_handling(model, tmp_path):
    path = save_model(model, tmp_path / "mvs.safetensors")
    loaded = load_model(path)
    assert isinstance(loaded, MonSterMVS) and loaded.config == model.config
    imgs, K, P, rng = _views(2, seed=8)
    with torch.inference_mode():
        assert torch.equal(loaded(imgs, K, P, rng, iters=3), model(imgs, K, P, rng, iters=3))
    assert load_model(path, num_depths=64).config.num_depths == 64
    with pytest.raises(CheckpointError, match="no official MVS checkpoint layout"):
        convert_checkpoint(path, tmp_path / "mvs_official.pth")
    # a stereo checkpoint initialises the MVS model (same layout); an RT one cannot
    stereo = save_model(build_model(tiny_config()).eval(), tmp_path / "stereo.safetensors")
    assert isinstance(load_model(stereo), MonSter)
    assert isinstance(load_model(stereo, variant="mvs"), MonSterMVS)
    rt = build_model(monsterpp.rt_config("vits"))
    torch.save({k: v for k, v in rt.state_dict().items()}, tmp_path / "rt.pth")
    with pytest.raises(CheckpointError, match="cannot build variant 'mvs' from 'rt' weights"):
        load_model(tmp_path / "rt.pth", variant="mvs")


def test_forward_is_capturable_as_one_graph(model):
    """No host synchronisation or data-dependent control flow in forward (torch.export would fail)."""
    imgs, K, P, rng = _views(2, seed=9)

    class Wrapped(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, images, intrinsics, poses, depth_range):
            return self.m(images, intrinsics, poses, depth_range, iters=2, return_confidence=True)

    program = torch.export.export(Wrapped(model), (imgs, K, P, rng), strict=False)
    with torch.no_grad():
        got, want = program.module()(imgs, K, P, rng), Wrapped(model)(imgs, K, P, rng)
    assert torch.allclose(got[0], want[0], rtol=1e-4) and torch.allclose(got[1], want[1], atol=1e-5)
