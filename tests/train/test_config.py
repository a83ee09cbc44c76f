"""Recipes (official numbers) and key=value overrides."""

import json

import pytest

from monsterpp.train.config import DEFAULTS, ConfigError, apply_overrides, flatten, from_json, merge, to_json
from monsterpp.train.recipes import build_config, expand_short_keys
from monsterpp.train.recipes import recipe, recipe_names

OFFICIAL = {
    # name: (model, lr, global batch, steps, crop, train_iters, max_disp, saturation, scale range, seed)
    "sceneflow": ("monsterpp_vitl", 2e-4, 12, 200000, [320, 736], 22, 192, [0.7, 1.3], (-0.2, 0.5), 666),
    "kitti": ("monsterpp_vitl", 1e-4, 12, 50000, [320, 736], 22, 192, [0.7, 1.3], (-0.2, 0.5), 655),
    "eth3d": ("monsterpp_vitl", 1e-4, 12, 100000, [320, 736], 21, 192, [0.0, 1.4], (-0.2, 0.4), 666),
    "middlebury": ("monsterpp_vitl", 1e-4, 8, 150000, [416, 1216], 20, 768, [0.0, 1.4], (-0.2, 0.4), 666),
    "mix_all": ("monsterpp_vitl", 1e-5, 64, 200000, [320, 736], 22, 416, [0.7, 1.3], (-0.2, 0.5), 666),
    "rt_sceneflow": ("rt_monsterpp", 2e-4, 12, 250000, [320, 736], 4, 192, [0.7, 1.3], (-0.2, 0.5), 666),
    "rt_kitti": ("rt_monsterpp", 1e-4, 12, 50000, [352, 1216], 4, 192, [0.7, 1.3], (-0.2, 0.5), 655),
    "rt_eth3d": ("rt_monsterpp", 2e-4, 8, 200000, [416, 800], 4, 192, [0.0, 1.4], (-0.2, 0.4), 666),
    "rt_middlebury": ("rt_monsterpp", 1e-4, 8, 100000, [352, 896], 4, 768, [0.0, 1.4], (-0.2, 0.4), 666),
    "rt_zero_shot": ("rt_monsterpp", 2e-4, 128, 500000, [320, 736], 4, 416, [0.7, 1.3], (-0.2, 0.5), 666),
}


@pytest.mark.parametrize("name", sorted(OFFICIAL))
def test_official_numbers(name):
    model, lr, bs, steps, crop, iters, max_disp, sat, (lo, hi), seed = OFFICIAL[name]
    c = recipe(name)
    assert c["recipe"] == name
    assert c["model"]["name"] == model and c["model"]["max_disp"] == max_disp
    assert c["optim"]["lr"] == lr and c["train"]["batch_size"] == bs and c["train"]["max_steps"] == steps
    assert c["augment"]["crop_size"] == crop and c["train"]["train_iters"] == iters
    assert c["augment"]["saturation_range"] == sat
    assert (c["augment"]["min_scale"], c["augment"]["max_scale"]) == (lo, hi)
    assert c["train"]["seed"] == seed
    # shared by every official script
    assert c["optim"]["weight_decay"] == 1e-5 and c["optim"]["eps"] == 1e-8 and c["optim"]["grad_clip"] == 1.0
    assert c["optim"]["pct_start"] == 0.01 and c["optim"]["extra_schedule_steps"] == 100
    assert c["optim"]["feature_head_lr_scale"] == 0.5 and c["optim"]["anneal_strategy"] == "linear"
    assert c["augment"]["do_flip"] is False and c["augment"]["yjitter"] is False
    assert c["train"]["precision"] == "bf16" and c["train"]["freeze_bn"] == "official"
    assert c["data"]["train"] and c["val"]["datasets"]
    json.loads(to_json(c))


def _repeats(c):
    return [(p["dataset"], p["repeat"]) for p in c["data"]["train"]]


def test_mixtures_keep_official_repeat_factors():
    assert _repeats(recipe("sceneflow")) == [("sceneflow", 1)]
    assert _repeats(recipe("kitti")) == [("kitti2012", 1), ("kitti2015", 1)]
    assert _repeats(recipe("rt_kitti")) == [("kitti2012", 200), ("kitti2015", 200), ("vkitti2", 1)]
    assert recipe("rt_kitti")["data"]["train"][2]["sparse"] is True  # RT's VKITTI2 loader is sparse
    assert _repeats(recipe("eth3d")) == [("eth3d", 1000), ("instereo2k", 10), ("crestereo", 1)]
    assert dict(_repeats(recipe("rt_eth3d"))) == {"fsd": 1, "tartanair": 1, "sceneflow": 1, "sintel": 50,
                                                 "eth3d": 1000, "instereo2k": 100, "crestereo": 2}
    mb = recipe("middlebury")["data"]["train"]
    assert [p["repeat"] for p in mb if p["dataset"].startswith("midd")] == [200, 200, 200, 200, 200, 400]
    assert ("booster", 10) in _repeats(recipe("middlebury")) and ("va", 1) in _repeats(recipe("middlebury"))
    assert not any(d in ("va", "booster") for d, _ in _repeats(recipe("rt_middlebury")))
    fts = dict(_repeats(recipe("mix_all")))
    assert fts == dict(_repeats(recipe("rt_zero_shot")))
    assert fts["carla_highres"] == 100 and fts["booster"] == 60 and fts["instereo2k"] == 40 and fts["vkitti2"] == 4
    assert len(fts) == 18
    # two-stage recipes: stage 2 starts from stage 1
    assert recipe("eth3d")["model"]["init"] == "eth3d_stage1.pth"
    assert recipe("middlebury")["model"]["init"] == "middlebury_stage1.pth"
    assert "RECONSTRUCTED" in recipe("eth3d_stage1")["description"]


def test_every_recipe_merges_and_synthetic_ones_are_small():
    assert {"synthetic", "synthetic_rt", "eth3d_stage1", "middlebury_stage1"} <= set(recipe_names())
    for name in recipe_names():
        c = recipe(name)
        assert set(c) == set(DEFAULTS)
    s = recipe("synthetic_rt")
    assert s["model"]["name"] == "rt_monsterpp" and s["train"]["precision"] == "fp32"
    assert s["data"]["num_workers"] == 0 and s["data"]["train"][0]["dataset"] == "synthetic"
    with pytest.raises(ConfigError, match="did you mean 'kitti'"):
        recipe("kiti")


def test_overrides_are_typed_by_the_default():
    c = build_config("synthetic_rt", [
        "optim.lr=1e-3", "train.max_steps=7", "train.precision=bf16", "log.tensorboard=false",
        "augment.crop_size=32,64", "augment.saturation_range=[0.5, 1.5]", "model.init=some.pth",
        "ckpt.keep=0", "model.config.hidden_dims=[16,32,48]", "val.datasets=[]", "augment.img_gamma=[0.9,1.1]",
    ])
    assert c["optim"]["lr"] == 1e-3 and isinstance(c["optim"]["lr"], float)
    assert c["train"]["max_steps"] == 7 and isinstance(c["train"]["max_steps"], int)
    assert c["train"]["precision"] == "bf16" and c["log"]["tensorboard"] is False
    assert c["augment"]["crop_size"] == [32, 64]
    assert c["augment"]["saturation_range"] == [0.5, 1.5]
    assert c["model"]["init"] == "some.pth" and c["ckpt"]["keep"] == 0
    assert c["model"]["config"] == {"hidden_dims": [16, 32, 48]}
    assert c["val"]["datasets"] == [] and c["augment"]["img_gamma"] == [0.9, 1.1]
    assert build_config("synthetic_rt", ["train.max_steps=1e3"])["train"]["max_steps"] == 1000
    assert build_config("synthetic_rt", ["model.init=none"])["model"]["init"] is None


@pytest.mark.parametrize("bad, match", [
    ("optim.lrr=1", "did you mean 'optim.lr'"),
    ("train.max_steps=1.5", "integer"),
    ("log.tensorboard=maybe", "boolean"),
    ("train.max_steps", "key=value"),
    ("every=3", "ambiguous"),
    ("nosuchkey=1", "unknown config key"),
])
def test_bad_overrides(bad, match):
    with pytest.raises(ConfigError, match=match):
        build_config("synthetic_rt", [bad])


def test_short_keys_and_json_round_trip():
    assert expand_short_keys(["max_steps=2", "lr=0.1", "optim.lr=3"]) == ["train.max_steps=2", "optim.lr=0.1", "optim.lr=3"]
    c = build_config("rt_kitti", ["max_steps=5"])
    assert c["train"]["max_steps"] == 5
    assert from_json(to_json(c)) == c
    assert flatten({"a": {"b": 1, "c": [1]}}) == {"a.b": 1, "a.c": [1]}
    with pytest.raises(ConfigError):
        merge(DEFAULTS, {"train": {"nope": 1}})
    assert apply_overrides(DEFAULTS, []) == DEFAULTS
