"""Checkpoint loading, conversion and refusal of files that do not fit."""

import json
import pickle

import pytest
import torch

import monsterpp
from monsterpp.core.config import monster_config, rt_config
from monsterpp.core.errors import CheckpointError
from monsterpp.models.checkpoints import detect_encoder, detect_variant, official_to_ours, ours_to_official, save_model
from monsterpp.models.factory import build_model, convert_checkpoint
from _support.parity import load_layout, official_state_dict

LAYOUTS = {
    "monster_vits": monster_config("vits"),
    "monster_vitb": monster_config("vitb"),
    "monster_vitl": monster_config("vitl"),
    "rt_vits": rt_config("vits"),
}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_layout_maps_one_to_one(name):
    """Every official key maps onto exactly one of our tensors with the same shape and dtype, and
    every one of our tensors is covered (nothing left over either way)."""
    cfg = LAYOUTS[name]
    with torch.device("meta"):  # shapes only: no memory for the 390M-parameter ViT-L model
        model = build_model(cfg)
    ours = model.state_dict()
    layout = load_layout(name)
    mapped = {}
    for key, shape, dtype in layout:
        new = official_to_ours(key, cfg.variant)
        assert new is not None, f"no rule for {key}"
        assert new not in mapped, f"{key} and {mapped.get(new)} both map to {new}"
        mapped[new] = key
        assert new in ours, f"{key} -> {new} is not a parameter of our model"
        assert list(ours[new].shape) == list(shape), f"{key}: {shape} vs {list(ours[new].shape)}"
        assert str(ours[new].dtype).replace("torch.", "") == dtype, key
        assert ours_to_official(new, cfg.variant) == key
    assert set(ours) == set(mapped), f"not in the official layout: {sorted(set(ours) - set(mapped))[:5]}"
    assert len(layout) == len(ours)


def test_detection_from_keys_and_shapes():
    assert detect_variant(k for k, _, _ in load_layout("rt_vits")) == "rt"
    assert detect_variant(k for k, _, _ in load_layout("monster_vitb")) == "monster"
    for name, enc in (("monster_vits", "vits"), ("monster_vitb", "vitb"), ("monster_vitl", "vitl")):
        shapes = {k: torch.empty(s, device="meta") for k, s, _ in load_layout(name) if "patch_embed" in k}
        assert detect_encoder(shapes) == enc
    with pytest.raises(CheckpointError, match="neither MonSter"):
        detect_variant(["backbone.conv1.weight"])


@pytest.fixture(scope="module")
def rt_official():
    return official_state_dict("rt_vits", seed=8)


@pytest.mark.parametrize("wrap", ["plain", "state_dict", "ckpt", "model", "module_prefix", "nested"])
def test_wrappers_and_prefixes(tmp_path, rt_official, wrap):
    sd = rt_official
    if wrap == "state_dict":
        obj = {"state_dict": sd, "optimizer": {}}
    elif wrap == "ckpt":
        obj = {"ckpt": sd, "step": 3}
    elif wrap == "model":
        obj = {"model": sd}
    elif wrap == "module_prefix":
        obj = {f"module.{k}": v for k, v in sd.items()}
    elif wrap == "nested":
        obj = {"state_dict": {f"module.{k}": v for k, v in sd.items()}}
    else:
        obj = sd
    path = tmp_path / "KITTI_2015.pth"
    torch.save(obj, path)
    model = monsterpp.load_model(path)
    assert model.config.variant == "rt" and model.config.encoder == "vits"
    assert model.config.hidden_dims == (32, 64, 96)
    assert not model.training
    key = "update_block_list.2.gru04.convq.bias"
    assert torch.equal(model.state_dict()[official_to_ours(key, "rt")], sd[key])


def test_release_settings_by_file_name_and_override(tmp_path, rt_official):
    for name, expected in (("Zero_shot.pth", 416), ("KITTI_2012.pth", 192), ("my_finetune.pth", 192)):
        path = tmp_path / name
        torch.save(rt_official, path)
        assert monsterpp.load_model(path).config.max_disp == expected
    assert monsterpp.load_model(tmp_path / "Zero_shot.pth", max_disp=256, iters=8).config.max_disp == 256
    assert monsterpp.RELEASES["Middlebury_large.pth"].config.max_disp == 768
    assert monsterpp.RELEASES["Mix_all_large.pth"].config.max_disp == 416


def test_refuses_checkpoint_that_does_not_fit(tmp_path, rt_official):
    sd = dict(rt_official)
    del sd["update_block_mix_mono.disp_head.conv2.bias"]
    sd["extra_head.weight"] = torch.zeros(3)
    sd["classifier.weight"] = torch.zeros(1, 8, 3, 3, 1)
    path = tmp_path / "broken.pth"
    torch.save(sd, path)
    with pytest.raises(CheckpointError) as err:
        monsterpp.load_model(path)
    msg = str(err.value)
    assert "broken.pth does not fit RT-MonSter++" in msg
    assert "1 missing: gru_sga.disp_head.conv2.bias" in msg
    assert "1 unexpected: extra_head.weight" in msg
    assert "classifier.weight: checkpoint (1, 8, 3, 3, 1) vs model (1, 8, 3, 3, 3)" in msg


def test_refuses_unreadable_and_unsafe_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        monsterpp.load_model(tmp_path / "nope.pth")
    corrupt = tmp_path / "corrupt.pth"
    corrupt.write_bytes(b"PK\x03\x04 this is not a checkpoint")
    with pytest.raises(CheckpointError, match=r"corrupt.pth: cannot be read as a PyTorch checkpoint \(corrupt or truncated file\)"):
        monsterpp.load_model(corrupt)

    class Evil:
        def __reduce__(self):
            return (print, ("code ran",))

    evil = tmp_path / "evil.pth"
    with open(evil, "wb") as f:
        pickle.dump({"state_dict": Evil()}, f)
    with pytest.raises(CheckpointError, match="pickled Python objects besides tensors"):
        monsterpp.load_model(evil)
    truncated = tmp_path / "truncated.pth"
    torch.save({"w": torch.zeros(100)}, truncated)
    truncated.write_bytes(truncated.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="truncated.pth: cannot be read"):
        monsterpp.load_model(truncated)
    notsd = tmp_path / "list.pth"
    torch.save([1, 2, 3], notsd)
    with pytest.raises(CheckpointError, match="no state dict found"):
        monsterpp.load_model(notsd)
    bad_st = tmp_path / "bad.safetensors"
    bad_st.write_bytes(b"\x00" * 20)
    with pytest.raises(CheckpointError, match="not a readable safetensors"):
        monsterpp.load_model(bad_st)


def test_safetensors_and_official_round_trip(tmp_path, rt_official):
    src = tmp_path / "Zero_shot.pth"
    torch.save({"state_dict": rt_official}, src)
    ours = convert_checkpoint(src, tmp_path / "rt.safetensors")
    cfg = json.loads(ours.with_suffix(".json").read_text())
    assert cfg["variant"] == "rt" and cfg["max_disp"] == 416 and cfg["hidden_dims"] == [32, 64, 96]
    model = monsterpp.load_model(ours)
    assert model.config.max_disp == 416  # from the embedded config, not from the file name
    back = convert_checkpoint(ours, tmp_path / "back.pth")
    sd_back = torch.load(back, weights_only=True)
    assert set(sd_back) == set(rt_official)
    assert all(torch.equal(sd_back[k], rt_official[k]) for k in rt_official)

    torch.manual_seed(0)
    left, right = torch.rand(2, 1, 3, 64, 128) * 255
    a = monsterpp.load_model(src)(left, right)
    b = model(left, right)
    assert torch.equal(a, b)


def test_save_is_atomic_and_keeps_old_file_on_failure(tmp_path, monkeypatch):
    model = build_model(rt_config("vits"))
    path = save_model(model, tmp_path / "m.safetensors")
    before = path.read_bytes()
    import safetensors.torch as st

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(st, "save", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_model(model, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_create_model_registry():
    m = monsterpp.create_model("rt_monsterpp", max_disp=256)
    assert m.config.variant == "rt" and m.config.max_disp == 256
    with pytest.raises(ValueError, match="unknown model"):
        monsterpp.create_model("nonexistent")


def test_load_depth_anything_v2_checkpoint(tmp_path):
    """A file in the official Depth Anything V2 layout initialises the monocular branch."""
    sd = official_state_dict("monster_vits", seed=4)
    da = {"pretrained." + k[len("mono_encoder."):]: v for k, v in sd.items() if k.startswith("mono_encoder.")}
    da.update({"depth_head." + k[len("mono_decoder."):]: v for k, v in sd.items() if k.startswith("mono_decoder.")})
    path = tmp_path / "depth_anything_v2_vits.pth"
    torch.save(da, path)
    model = monsterpp.create_model("monsterpp_vits")
    before = model.stem2[0].conv.weight.clone()
    counts = monsterpp.models.checkpoints.load_depth_anything(model, path)
    assert counts == {"encoder": 175, "depth_head": 64, "feature_head": 58}
    assert torch.equal(model.mono.encoder.blocks[3].attn.qkv.weight, da["pretrained.blocks.3.attn.qkv.weight"])
    assert torch.equal(model.mono.depth_head.scratch.output_conv2[2].weight, da["depth_head.scratch.output_conv2.2.weight"])
    # The feature head starts as a copy of the depth head's shared layers.
    assert torch.equal(model.mono.feature_head.scratch.refinenet2.out_conv.weight,
                       da["depth_head.scratch.refinenet2.out_conv.weight"])
    assert torch.equal(model.stem2[0].conv.weight, before)

    vitb = monsterpp.create_model("monsterpp_vitb")
    with pytest.raises(CheckpointError, match="ViT width 384 does not match the model's vitb encoder"):
        monsterpp.models.checkpoints.load_depth_anything(vitb, path)
    torch.save(sd, tmp_path / "monster.pth")
    with pytest.raises(CheckpointError, match="not a Depth Anything V2 checkpoint"):
        monsterpp.models.checkpoints.load_depth_anything(model, tmp_path / "monster.pth")


def test_half_precision_file_loads_into_a_float32_model(tmp_path):
    import monsterpp
    m = monsterpp.create_model("monsterpp_tiny")
    full = monsterpp.save_model(m, tmp_path / "full.safetensors")
    half = monsterpp.save_model(m, tmp_path / "half.safetensors", dtype=torch.float16,
                                metadata={"licence": "Apache-2.0"})
    assert 0.45 < half.stat().st_size / full.stat().st_size < 0.55
    from safetensors import safe_open
    with safe_open(str(half), framework="pt") as f:
        assert f.metadata()["licence"] == "Apache-2.0"
        assert f.get_tensor("gru_mgr.disp_head.conv1.weight").dtype == torch.float16
    back = monsterpp.load_model(half)
    assert back.config == m.config
    for (k, a), b in zip(m.state_dict().items(), back.state_dict().values()):
        assert b.dtype == a.dtype, k                     # float32 restored (ints stay ints)
        if a.is_floating_point():
            assert torch.equal(b, a.half().float()), k   # the values are the float16-rounded ones
