"""monsterpp.data.datasets: the dataset classes over tiny copies of the real layouts (monsterpp.testing.layouts)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from monsterpp.data import datasets as D
import monsterpp.testing.layouts as F
from _support.datasets import _by_name, _check


@pytest.mark.parametrize("make,cls,kw", [
    (F.make_fsd, D.FSD, {}), (F.make_crestereo, D.CREStereo, {}), (F.make_tartanair, D.TartanAir, {}),
    (F.make_sintel, D.SintelStereo, {}), (F.make_fallingthings, D.FallingThings, {}),
    (F.make_instereo2k, D.InStereo2K, {}), (F.make_vkitti2, D.VirtualKITTI2, {}),
    (F.make_booster, D.Booster, {}), (F.make_carla, D.CARLAHighRes, {}), (F.make_middlebury2014, D.Middlebury2014, {}),
])
def test_training_sets_decode(tmp_path, make, cls, kw):
    root, truth = make(str(tmp_path))
    _check(cls(root, **kw), truth)


def test_sintel_large_disparity_does_not_wrap(tmp_path):
    root, _ = F.make_sintel(str(tmp_path))
    s = D.SintelStereo(root, passes=("final",))[0]
    assert s["disp"][~s["occ"] & s["valid"]].min() >= 300.0  # 4*R = 300 would wrap to 44 in uint8


def test_kenburns(tmp_path):
    pytest.importorskip("OpenEXR")
    root, truth = F.make_kenburns(str(tmp_path))
    _check(D.KenBurns3D(root), truth, atol=1e-3)


@pytest.mark.parametrize("year,cls", [(2015, D.KITTI2015), (2012, D.KITTI2012)])
def test_kitti(tmp_path, year, cls):
    root, truth = F.make_kitti(str(tmp_path), year)
    ds = cls(root, "training", gt="occ")
    assert len(ds) == 2  # the _11 frames have no GT and are not listed
    _check(ds, truth)
    s = ds[0]
    np.testing.assert_array_equal(s["occ"], truth["000000_10"]["valid"] & ~truth["000000_10"]["nocc"])
    noc = cls(root, "training", gt="noc")[0]
    np.testing.assert_array_equal(noc["valid"], truth["000000_10"]["nocc"])
    test = cls(root, "testing")[1]
    assert "disp" not in test and test["meta"]["name"] == "000001_10"


def test_middeval3_masks_calib_and_full_res_gt(tmp_path):
    root, truth = F.make_middeval3(str(tmp_path))
    ds = D.MiddEval3(tmp_path, "training", "H")  # the folder above MiddEval3 is accepted
    _check(ds, {k[2:]: v for k, v in truth.items() if k.startswith("H/")})
    s = ds[0]
    assert s["meta"]["calib"].ndisp == 8 and s["meta"]["calib"].baseline == pytest.approx(176.252)
    assert not s["valid"][0, 0] and s["occ"][:, :3][1:].all()
    nocc = D.MiddEval3(root, "training", "H", nocc_only=True)[0]
    np.testing.assert_array_equal(nocc["valid"], truth["H/Adirondack"]["nocc"])
    full = D.MiddEval3(root, "training", "H", gt_resolution="F")[0]
    assert full["left"].shape[:2] == (12, 24) and full["disp"].shape == (24, 48) and full["meta"]["scale"] == 2
    assert "disp" not in D.MiddEval3(root, "test", "H")[0]


def test_eth3d(tmp_path):
    root, truth = F.make_eth3d(str(tmp_path))
    _check(D.ETH3D(root), truth)
    assert len(D.ETH3D(root, "test")) == 2


@pytest.mark.parametrize("layout", ["freiburg", "merged"])
def test_sceneflow_layouts(tmp_path, layout):
    root, truth = F.make_sceneflow(str(tmp_path), layout)
    train = D.SceneFlow(root, "TRAIN")
    assert len(train) == 4  # 2 Things + Monkaa + Driving
    test = D.SceneFlow(root, "TEST")
    assert len(test) == 3
    got = _by_name(test)
    for name, s in got.items():
        t = truth[name]
        np.testing.assert_array_equal(s["valid"], t["valid"])  # 600 px > 512 is not valid
        np.testing.assert_allclose(s["disp"], t["disp"])
    things = D.FlyingThings3D(root if layout == "merged" else f"{root}/FlyingThings3D", "TEST",
                              exclude=["TEST/A/0000/left/0007.png"])
    assert len(things) == 2


def test_raft_subset_is_seeded_permutation():
    idx = D.raft_things_subset(4370)
    assert len(idx) == 400 and idx == sorted(idx)
    np.random.seed(1000)
    assert set(idx) == set(np.random.permutation(4370)[:400].tolist())


def test_missing_root_and_empty_layout(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"(?s)does not exist.*two_view_training"):
        D.ETH3D(tmp_path / "nope")
    with pytest.raises(D.DatasetLayoutError, match=r"(?s)no stereo pairs.*image_2"):
        D.KITTI2015(tmp_path)


def test_missing_gt_file_names_path(tmp_path):
    root, _ = F.make_eth3d(str(tmp_path))
    import os
    os.remove(os.path.join(root, "two_view_training_gt", "playground_1s", "disp0GT.pfm"))
    ds = D.ETH3D(root)
    with pytest.raises(FileNotFoundError, match="playground_1s.*disp0GT.pfm"):
        ds[1]


def test_mixture_repeats_and_torch_adapter(tmp_path):
    a = D.ETH3D(F.make_eth3d(str(tmp_path / "e"))[0])
    b = D.CARLAHighRes(F.make_carla(str(tmp_path / "c"))[0])
    mix = a + b * 3
    assert isinstance(mix, D.MixtureDataset) and len(mix) == 2 + 3
    assert [mix[i]["meta"]["dataset"] for i in range(5)] == ["eth3d"] * 2 + ["carla_highres"] * 3
    assert len(D.MixtureDataset([(a, 2), (b, 0)])) == 4
    flip = lambda s: {**s, "left": s["left"][:, ::-1], "right": s["right"][:, ::-1]}
    t = D.TorchStereoDataset(mix, transform=flip)
    batch = torch.utils.data.DataLoader(t, batch_size=2)
    first = next(iter(batch))
    assert first["left"].shape == (2, 3, 24, 48) and first["left"].dtype == torch.float32
    assert first["disp"].shape == (2, 1, 24, 48) and first["valid"].shape == (2, 24, 48)
    assert float(first["left"].max()) > 1.0  # RGB in [0, 255], not normalised


def test_build_dataset():
    with pytest.raises(ValueError, match="unknown dataset"):
        D.build_dataset("nope", ".")
