"""Every monocular prior behind one interface (``monsterpp.mono.priors``), inside MonSter++.

The standalone priors compute the official functions (``test_priors``); here each one, wrapped as a
MonSter++ branch, computes the same depth from the stereo branch's input, declares the pyramid it
returns, loads its official checkpoint layout into a full-size model, and starts its feature head
from the official decoder as the MonSter++ constructor does.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from monsterpp.core.config import tiny_config
from monsterpp.core.errors import CheckpointError
from monsterpp.models.checkpoints import load_mono_weights
from monsterpp.models.factory import build_model, create_model
from monsterpp.mono import PRIORS, build_prior
from monsterpp.mono.dav1 import DepthAnythingV1, dav1_input
from monsterpp.mono.midas import MidasDPT
from monsterpp.mono.priors import DepthAnythingPrior, MidasPrior
from monsterpp.testing import seeded_param

LAYOUTS = Path(__file__).resolve().parents[1] / "fixtures" / "parity" / "priors"
SMALL = ["dav2_vitt", "dav1_vitt", "midas_beit_tiny"]


def _layout(name):
    return [tuple(x) for x in json.loads((LAYOUTS / f"{name}.json").read_text())]


def _seeded(model: torch.nn.Module, seed: int = 3) -> dict:
    """A state dict of ``model``'s layout under the parity weight rule (integer buffers as built)."""
    return {k: seeded_param(k, tuple(v.shape), seed) if v.is_floating_point() else v.clone()
            for k, v in model.state_dict().items()}


def _meta_state(layout: str) -> dict:
    dtypes = {"float32": torch.float32, "int64": torch.int64}
    return {k: torch.empty(shape, dtype=dtypes[d], device="meta") for k, shape, d in _layout(layout)}


def save_state_dict(sd: dict, path: Path) -> Path:
    """An official-style ``.pth`` file: a bare state dict."""
    torch.save(sd, path)
    return path


def _image(h=64, w=96, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 3, h, w, generator=g) * 2 - 1  # the stereo branch's [-1, 1]


def test_registered_priors():
    assert set(PRIORS) == {"dav2_vitt", "dav2_vits", "dav2_vitb", "dav2_vitl", "dav2_vitg", "dav1_vitt", "dav1_vits",
                           "dav1_vitb", "dav1_vitl", "midas_beit_large_512", "midas_beit_tiny"}
    with pytest.raises(Exception, match="midas_beit_huge"):
        build_prior("midas_beit_huge")


@pytest.mark.parametrize("name", SMALL)
def test_pyramid_is_the_declared_one(name):
    torch.manual_seed(0)
    prior = build_prior(name).eval()
    ref, other = _image(seed=1), _image(seed=2).repeat(2, 1, 1, 1)  # two other views (MVS-style)
    with torch.inference_mode():
        depth, feats_ref, feats_other = prior(ref, other)
    assert depth.dtype == torch.float32 and depth.shape[:2] == (1, 1) and (depth >= 0).all()
    assert len(feats_ref) == len(feats_other) == len(prior.feature_strides) == len(prior.feature_channels) == 4
    for f, g, c, s in zip(feats_ref, feats_other, prior.feature_channels, prior.feature_strides):
        assert f.shape == (1, c, 64 // s, 96 // s)
        assert g.shape == (2, c, 64 // s, 96 // s)
    assert prior.name == name


@pytest.mark.parametrize("name", SMALL)
def test_each_prior_batches_its_views_independently(name):
    torch.manual_seed(0)
    prior = build_prior(name).eval()
    ref, a, b = _image(seed=4), _image(seed=5), _image(seed=6)
    with torch.inference_mode():
        d1, r1, o1 = prior(ref, torch.cat((a, b)))
        d2, r2, o2 = prior(ref, a)
    assert torch.allclose(d1, d2, atol=1e-5)
    assert all(torch.allclose(x, y, atol=1e-5) for x, y in zip(r1, r2))
    assert all(torch.allclose(x[:1], y, atol=1e-5) for x, y in zip(o1, o2))


@pytest.mark.parametrize("name", SMALL)
def test_the_prior_alone_and_its_official_file(name, tmp_path):
    """``depth()`` is the branch's depth without the feature head; ``official_state_dict()`` is a file of
    the official layout that loads back into a fresh prior."""
    torch.manual_seed(0)
    prior = build_prior(name).eval()
    image = _image(seed=9)
    with torch.inference_mode():
        assert torch.equal(prior.depth(image), prior(image, image)[0])
    path = save_state_dict(prior.official_state_dict(), tmp_path / "prior.pth")
    torch.manual_seed(1)
    other = build_prior(name).eval()
    load_mono_weights(other, path)
    with torch.inference_mode():
        assert torch.equal(other.depth(image), prior.depth(image))


def test_dav1_prior_is_the_official_function_on_the_stereo_input(tmp_path):
    """The V1 branch = the standalone V1 model (official parity) on the resized, ImageNet-normalised view."""
    official = DepthAnythingV1("vits").eval()
    official.load_state_dict(_seeded(official), strict=True)
    path = save_state_dict(official.state_dict(), tmp_path / "depth_anything_vits14.pth")
    prior = DepthAnythingPrior("vits", version=1).eval()
    counts = load_mono_weights(prior, path)
    assert counts["encoder"] + counts["depth_head"] == len(official.state_dict())
    image = _image(seed=7)
    with torch.inference_mode():
        depth, _, _ = prior(image, image)
        resized = F.interpolate(image, scale_factor=14 / 16, mode="bilinear", align_corners=True)
        expected = official(dav1_input((resized + 1) * 127.5))
    assert depth.shape == (1, 1, 56, 84)
    assert torch.allclose(depth[:, 0], expected, atol=1e-5, rtol=1e-5)


def test_dav1_and_dav2_read_different_blocks():
    with torch.device("meta"):
        v1, v2 = DepthAnythingPrior("vitl", version=1), DepthAnythingPrior("vitl", version=2)
    assert v1.layers == (20, 21, 22, 23) and v2.layers == (4, 11, 17, 23)
    # The buffer that tells the two apart in a MonSter++ checkpoint (their parameters are the same).
    assert "intermediate_layers" in v1.state_dict() and "intermediate_layers" not in v2.state_dict()


def test_midas_prior_is_the_official_function_on_the_stereo_input(tmp_path):
    """MiDaS reads the stereo branch's [-1, 1] input as it is (its own normalisation) at the input size."""
    torch.manual_seed(0)
    official = MidasDPT("beitt16").eval()
    official.load_state_dict(_seeded(official), strict=True)
    path = save_state_dict(official.state_dict(), tmp_path / "midas_tiny.pt")
    prior = MidasPrior("beitt16").eval()
    counts = load_mono_weights(prior, path)
    assert counts["midas"] == len(official.state_dict())
    image = _image(seed=8)
    with torch.inference_mode():
        depth, _, _ = prior(image, image)
        expected = official(image)
    assert depth.shape == (1, 1, 64, 96)
    assert torch.allclose(depth[:, 0], expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name, layout", [("dav1_vitl", "prior_dav1_vitl"), ("dav1_vits", "prior_dav1_vits"),
                                          ("midas_beit_large_512", "prior_midas_beitl512")])
def test_official_layouts_load_into_full_size_monsterpp(name, layout):
    """A full-size MonSter++ with the prior takes the prior's released checkpoint strictly (shapes only)."""
    with torch.device("meta"):
        model = create_model("monsterpp_vitl" if "vitl" in name or "midas" in name else "monsterpp_vits", mono=name)
    sd = _meta_state(layout)
    parts = {n: dict(m.state_dict()) for n, _, m in model.mono.official_parts()}
    assert sum(len(p) for p in parts.values()) == len(sd)
    head = model.mono.feature_head_init(sd)
    assert head.keys() == model.mono.feature_head.state_dict().keys()
    assert all(head[k].shape == v.shape for k, v in model.mono.feature_head.state_dict().items())
    for n, prefix, module in model.mono.official_parts():
        part = {k[len(prefix):]: v for k, v in sd.items() if k.startswith(prefix)}
        missing, unexpected = module.load_state_dict(part, strict=False, assign=True)
        assert not missing and not unexpected, (n, missing[:3], unexpected[:3])


def test_feature_head_starts_from_the_decoder(tmp_path):
    torch.manual_seed(0)
    model = build_model(tiny_config(mono="midas_beit_tiny"))
    official = MidasDPT("beitt16")
    sd = _seeded(official, seed=11)
    path = save_state_dict(sd, tmp_path / "midas.pt")
    before = {k: v.clone() for k, v in model.state_dict().items() if not k.startswith("mono.")}
    counts = load_mono_weights(model, path)
    head = model.mono.feature_head.state_dict()
    assert counts["feature_head"] == len(head)
    assert torch.equal(head["refinenet2.resConfUnit1.conv1.weight"], sd["scratch.refinenet2.resConfUnit1.conv1.weight"])
    assert torch.equal(head["act_postprocess4.4.weight"], sd["pretrained.act_postprocess4.4.weight"])
    # The rest of the model is untouched.
    after = model.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in before.items())


def test_wrong_checkpoints_are_named(tmp_path):
    torch.manual_seed(0)
    midas = save_state_dict(_seeded(MidasDPT("beitt16")), tmp_path / "midas.pt")
    dav = save_state_dict(_seeded(DepthAnythingV1("vits")), tmp_path / "dav1.pth")
    dav1_message = r"not a checkpoint of the dav1_vits prior \(no 'depth_head\.' keys; a depth anything file"
    with pytest.raises(CheckpointError, match=dav1_message):
        load_mono_weights(DepthAnythingPrior("vits", version=1), midas)
    midas_message = r"not a checkpoint of the midas_beit_tiny prior \(no 'pretrained\.model\.' keys; a midas file"
    with pytest.raises(CheckpointError, match=midas_message):
        load_mono_weights(MidasPrior("beitt16"), dav)
    with pytest.raises(CheckpointError, match="does not fit"):
        load_mono_weights(DepthAnythingPrior("vitt", version=2), dav)
    with pytest.raises(CheckpointError, match="no monocular prior to load it into"):
        load_mono_weights(build_model(tiny_config(**_BASELINE)), dav)


_BASELINE = {"mono": "none", "feature_sharing": False, "fusion": "none", "mono_update": "none"}



@pytest.mark.parametrize("name, mono, params", [("monsterpp_vitl_dav1", "dav1_vitl", 388e6),
                                                ("monsterpp_beitl_midas", "midas_beit_large_512", 407e6)])
def test_registered_compatibility_models_are_recognised_from_their_keys(name, mono, params):
    """The paper's compatibility study, full size: the prior's checkpoint tells which prior it has (shapes only)."""
    from monsterpp.models.checkpoints import infer_config

    with torch.device("meta"):
        model = create_model(name)
    assert model.config.mono == mono
    assert sum(p.numel() for p in model.parameters()) == pytest.approx(params, rel=0.02)
    found = infer_config(model.state_dict())
    assert found.mono == mono and found.encoder == "vitl" and found.is_full()


@pytest.mark.parametrize("name", ["monsterpp_vitl_dav1", "monsterpp_beitl_midas", "monsterpp_vitl"])
def test_the_converter_round_trips_every_prior(name):
    """Ours -> the official MonSter++ layout -> ours gives the same keys, and they load strictly."""
    from monsterpp.models.checkpoints import convert_official_state_dict, to_official_state_dict

    with torch.device("meta"):
        model = create_model(name)
    sd = model.state_dict()
    official = to_official_state_dict(sd, "monster")
    assert not any(k.startswith("mono.") for k in official)  # every prior key is renamed to the official style
    back = convert_official_state_dict(official, "monster")
    assert back.keys() == sd.keys()
    model.load_state_dict(back, strict=True, assign=True)
