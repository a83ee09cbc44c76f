"""The official mixtures build with every member present (tiny real-layout copies under one data root)."""

from __future__ import annotations

import os

import pytest

import monsterpp.testing.layouts as F
import monsterpp.testing.layouts_fts as G
from monsterpp.train.config import apply_overrides
from monsterpp.train.data import build_train_dataset
from monsterpp.train.recipes import recipe

pytest.importorskip("OpenEXR")  # 3D Ken Burns, IRS and StereoBlur GT are EXR
pytest.importorskip("h5py")     # Spring GT is HDF5

MAKERS = {
    "sceneflow": lambda r: F.make_sceneflow(r, "freiburg"), "fsd": F.make_fsd, "tartanair": F.make_tartanair,
    "crestereo": F.make_crestereo, "3dkenburns": F.make_kenburns, "irs": G.make_irs,
    "dynamic_replica": G.make_dynamic_replica, "fallingthings": F.make_fallingthings, "vkitti2": F.make_vkitti2,
    "spring": G.make_spring, "va": G.make_va, "sintel": F.make_sintel, "instereo2k": F.make_instereo2k,
    "booster": F.make_booster, "carla_highres": F.make_carla, "stereoblur": G.make_stereoblur,
    "simsin": G.make_simsin, "unrealstereo4k": G.make_unrealstereo4k, "middlebury_legacy": G.make_middlebury_legacy,
    "middlebury2014": F.make_middlebury2014, "middlebury2021": G.make_middlebury2021,
    "middeval3": lambda r: F.make_middeval3(r),
}


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("stereo_data"))
    made = set()
    for name in ("mix_all", "rt_zero_shot", "middlebury_stage1", "middlebury"):
        for p in recipe(name)["data"]["train"]:
            key = (p["dataset"], p["root"])
            if key not in made:
                MAKERS[p["dataset"]](os.path.join(root, p["root"]))
                made.add(key)
    return root


@pytest.mark.parametrize("name", ["mix_all", "rt_zero_shot", "middlebury_stage1", "middlebury"])
def test_official_mixture_builds_with_every_member(data_root, name):
    cfg = apply_overrides(recipe(name), ["data.root=" + data_root, "augment.crop_size=8,16"])
    assert cfg["data"]["skip_unavailable"] is False
    specs = cfg["data"]["train"]
    ts = build_train_dataset(cfg)
    assert len(ts.parts) == len(specs)  # nothing skipped
    assert [type(ds).name for ds, _ in ts.parts] == [s["dataset"] for s in specs]
    assert [k for _, k in ts.parts] == [s["repeat"] for s in specs]
    assert len(ts) == sum(len(ds) * k for ds, k in ts.parts)
    start = 0
    for (ds, k), end in zip(ts.parts, ts.ends):  # one augmented sample from every part decodes
        s = ts[(start, 0)]
        assert s["left"].shape == (3, 8, 16) and s["disp"].shape == (1, 8, 16) and s["valid"].shape == (8, 16)
        start = end
