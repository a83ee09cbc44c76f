"""Tiny datasets in their real on-disk layouts, written in the true file formats, with known GT: what
the dataset readers are tested against (the test suite, the readers' fuzzing in ``benchmarks/``).

Each ``make_*`` writes under a folder and returns ``(root, truth)`` where ``truth`` maps the
sample name the dataset class should produce to the arrays it should decode (``disp``,
``valid``, masks). Raw encodings are computed here with plain numpy (not with
``monsterpp.io.encodings``) so the loader tests are not circular.
"""

from __future__ import annotations

import json
import os
from typing import Dict, Tuple

import numpy as np
from PIL import Image

from monsterpp.io.formats import write_image, write_kitti_disparity, write_pfm

Truth = Dict[str, Dict[str, np.ndarray]]


def texture(h: int, w: int, seed: int) -> np.ndarray:
    """Blurred random RGB texture, uint8 (h, w, 3): enough structure for block matching."""
    rng = np.random.RandomState(seed)
    t = rng.rand(h + 4, w + 4, 3)
    k = np.ones(3) / 3.0  # separable box blur keeps edges matchable but not aliased
    t = np.apply_along_axis(lambda r: np.convolve(r, k, "same"), 0, t)
    t = np.apply_along_axis(lambda r: np.convolve(r, k, "same"), 1, t)
    t = (t - t.min()) / (t.max() - t.min())
    return (t[2:-2, 2:-2] * 255).astype(np.uint8)


def stereo_pair(h: int, w: int, d: int, seed: int = 0) -> Tuple[np.ndarray, np.ndarray]:
    """Left/right views of a fronto-parallel plane at integer disparity ``d``: right[x - d] = left[x]."""
    tex = texture(h, w + d, seed)
    return tex[:, :w].copy(), tex[:, d:d + w].copy()


def _mk(path: str) -> str:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    return path


def _png(path: str, arr: np.ndarray) -> None:
    Image.fromarray(arr).save(_mk(path))


def _pair(left: str, right: str, h: int, w: int, d: int, seed: int) -> None:
    lt, rt = stereo_pair(h, w, d, seed)
    write_image(_mk(left), lt)
    write_image(_mk(right), rt)


def _calib(path: str, w: int, h: int, ndisp: int, isint: int = 0) -> None:
    with open(_mk(path), "w") as f:
        f.write(f"cam0=[100.5 0 {w / 2}; 0 100.5 {h / 2}; 0 0 1]\ncam1=[100.5 0 {w / 2 + 3}; 0 100.5 {h / 2}; 0 0 1]\n"
                f"doffs=3\nbaseline=176.252\nwidth={w}\nheight={h}\nndisp={ndisp}\nisint={isint}\n"
                f"vmin=2\nvmax=20\ndyavg=0.1\ndymax=0.3\n")


# ----------------------------------------------------------------------------- KITTI
def make_kitti(root: str, year: int = 2015, n: int = 2, h: int = 24, w: int = 48, d: int = 4) -> Tuple[str, Truth]:
    """KITTI 2012/2015 training+testing; occ GT valid except a few holes, noc = occ minus the left band."""
    left_dir, right_dir = ("image_2", "image_3") if year == 2015 else ("colored_0", "colored_1")
    occ_dir, noc_dir = ("disp_occ_0", "disp_noc_0") if year == 2015 else ("disp_occ", "disp_noc")
    truth: Truth = {}
    for i in range(n):
        name = f"{i:06d}_10"
        tr = os.path.join(root, "training")
        _pair(f"{tr}/{left_dir}/{name}.png", f"{tr}/{right_dir}/{name}.png", h, w, d, seed=i)
        _pair(f"{tr}/{left_dir}/{i:06d}_11.png", f"{tr}/{right_dir}/{i:06d}_11.png", h, w, d, seed=i)  # no GT
        disp = np.full((h, w), float(d), np.float32) + np.linspace(0, 0.5, w, dtype=np.float32)[None]
        valid = np.ones((h, w), bool)
        valid[0, :5] = False
        noc = valid.copy()
        noc[:, :d] = False  # the band seen only by the left camera
        write_kitti_disparity(_mk(f"{tr}/{occ_dir}/{name}.png"), disp, valid)
        write_kitti_disparity(_mk(f"{tr}/{noc_dir}/{name}.png"), disp, noc)
        t = {"disp": np.where(valid, np.round(disp * 256) / 256, 0).astype(np.float32), "valid": valid, "nocc": noc}
        if year == 2015:
            obj = np.zeros((h, w), np.uint8)
            obj[h // 2:, w // 2:] = 1 + i
            _png(f"{tr}/obj_map/{name}.png", obj)
            t["obj_map"] = obj
        truth[name] = t
        _pair(f"{root}/testing/{left_dir}/{name}.png", f"{root}/testing/{right_dir}/{name}.png", h, w, d, seed=10 + i)
    return root, truth


# ----------------------------------------------------------------------------- Middlebury / ETH3D
def _midd_gt(h: int, w: int, d: float) -> Tuple[np.ndarray, np.ndarray]:
    disp = np.full((h, w), d, np.float32)
    disp[0, 0] = np.inf  # unknown
    mask = np.full((h, w), 255, np.uint8)
    mask[:, :3] = 128  # occluded band
    mask[0, 0] = 0
    return disp, mask


def make_middeval3(root: str, scenes=("Adirondack", "Jadeplant"), h: int = 24, w: int = 48, d: int = 4) -> Tuple[str, Truth]:
    """MiddEval3 trainingF (h, w) and trainingH (h/2, w/2, disparity halved), plus testH."""
    truth: Truth = {}
    base = os.path.join(root, "MiddEval3")
    for k, scene in enumerate(scenes):
        for res, s in (("F", 1), ("H", 2)):
            sd = os.path.join(base, f"training{res}", scene)
            hh, ww, dd = h // s, w // s, d // s
            _pair(f"{sd}/im0.png", f"{sd}/im1.png", hh, ww, dd, seed=k)
            disp, mask = _midd_gt(hh, ww, dd)
            write_pfm(_mk(f"{sd}/disp0GT.pfm"), disp)
            _png(f"{sd}/mask0nocc.png", mask)
            _calib(f"{sd}/calib.txt", ww, hh, ndisp=16 // s)
            truth[f"{res}/{scene}"] = {"disp": np.where(np.isfinite(disp), disp, 0), "valid": np.isfinite(disp),
                                       "nocc": mask == 255, "occ": mask == 128}
        td = os.path.join(base, "testH", scene)
        _pair(f"{td}/im0.png", f"{td}/im1.png", h // 2, w // 2, d // 2, seed=5 + k)
        _calib(f"{td}/calib.txt", w // 2, h // 2, ndisp=8)
    return base, truth


def make_eth3d(root: str, scenes=("delivery_area_1l", "playground_1s"), h: int = 24, w: int = 48, d: int = 4) -> Tuple[str, Truth]:
    truth: Truth = {}
    for k, scene in enumerate(scenes):
        sd = os.path.join(root, "two_view_training", scene)
        _pair(f"{sd}/im0.png", f"{sd}/im1.png", h, w, d, seed=k)
        _calib(f"{sd}/calib.txt", w, h, ndisp=16)
        disp, mask = _midd_gt(h, w, d)
        gd = os.path.join(root, "two_view_training_gt", scene)
        write_pfm(_mk(f"{gd}/disp0GT.pfm"), disp)
        _png(f"{gd}/mask0nocc.png", mask)
        truth[scene] = {"disp": np.where(np.isfinite(disp), disp, 0), "valid": np.isfinite(disp), "nocc": mask == 255}
        td = os.path.join(root, "two_view_test", scene + "_test")
        _pair(f"{td}/im0.png", f"{td}/im1.png", h, w, d, seed=9 + k)
    return root, truth


def make_middlebury2014(root: str, h: int = 20, w: int = 40, d: int = 3) -> Tuple[str, Truth]:
    sd = os.path.join(root, "Motorcycle-perfect")
    _pair(f"{sd}/im0.png", f"{sd}/im1.png", h, w, d, seed=3)
    for r in ("im1E", "im1L"):
        write_image(f"{sd}/{r}.png", stereo_pair(h, w, d, seed=3)[1])
    disp, _ = _midd_gt(h, w, d)
    write_pfm(f"{sd}/disp0.pfm", disp)
    _calib(f"{sd}/calib.txt", w, h, ndisp=16)
    return root, {"Motorcycle-perfect/im1": {"disp": np.where(np.isfinite(disp), disp, 0), "valid": np.isfinite(disp)}}


# ----------------------------------------------------------------------------- Scene Flow
def make_sceneflow(root: str, layout: str = "freiburg", h: int = 16, w: int = 32) -> Tuple[str, Truth]:
    """Things TRAIN (2) + TEST (3), Monkaa (1), Driving (1) in the Freiburg or the merged layout."""
    truth: Truth = {}
    things = [("TRAIN", "A", "0000", "0006"), ("TRAIN", "B", "0001", "0007"),
              ("TEST", "A", "0000", "0006"), ("TEST", "A", "0000", "0007"), ("TEST", "C", "0149", "0015")]
    entries = [(("FlyingThings3D",) if layout == "freiburg" else ()) + (s, l, sc, f) for s, l, sc, f in things]
    entries.append(("Monkaa", "a_rain_of_stones_x2", "0000") if layout == "freiburg" else ("TRAIN", "a_rain_of_stones_x2", "0000"))
    drv = ("35mm_focallength", "scene_forwards", "fast", "0001")
    entries.append(("Driving",) + drv if layout == "freiburg" else ("TRAIN",) + drv)
    for k, e in enumerate(entries):
        pre = (e[0],) if layout == "freiburg" else ()
        rest = e[len(pre):]
        dirs, frame = rest[:-1], rest[-1]
        disp = np.full((h, w), 2.0 + k, np.float32)
        disp[0, 0] = 600.0  # beyond the 512 px validity cap
        left = os.path.join(root, *pre, "frames_finalpass", *dirs, "left", frame + ".png")
        right = os.path.join(root, *pre, "frames_finalpass", *dirs, "right", frame + ".png")
        _pair(left, right, h, w, 2 + k, seed=k)
        write_pfm(_mk(os.path.join(root, *pre, "disparity", *dirs, "left", frame + ".pfm")), disp)
        write_pfm(_mk(os.path.join(root, *pre, "disparity", *dirs, "right", frame + ".pfm")), disp)
        truth["/".join(pre + dirs + ("left", frame + ".png"))] = {"disp": disp, "valid": disp < 512}
    return root, truth


# ----------------------------------------------------------------------------- Basic Training Set
def make_fsd(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    d = np.round(np.linspace(0.5, 300.0, h * w).reshape(h, w), 3).astype(np.float64)
    v = np.rint(d * 1000).astype(np.int64)
    rgb = np.stack([v // 65025, (v // 255) % 255, v % 255], -1).astype(np.uint8)
    data = os.path.join(root, "part0", "scene0", "dataset", "data")
    _pair(f"{data}/left/rgb/0000.jpg", f"{data}/right/rgb/0000.jpg", h, w, 2, 0)
    _png(_mk(f"{data}/left/disparity/0000.png"), rgb)
    return root, {"part0/scene0/dataset/data/left/rgb/0000.jpg": {"disp": d.astype(np.float32), "valid": d < 512}}


def make_crestereo(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    raw = (np.arange(h * w).reshape(h, w) * 37 % 8000).astype(np.uint16)
    _pair(f"{root}/tree/0001_left.jpg", f"{root}/tree/0001_right.jpg", h, w, 2, 1)
    _png(f"{root}/tree/0001_left.disp.png", raw)
    return root, {"tree/0001": {"disp": raw / 32.0, "valid": np.ones((h, w), bool)}}


def make_tartanair(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    depth = np.linspace(1.0, 40.0, h * w).reshape(h, w).astype(np.float32)
    seq = os.path.join(root, "abandonedfactory", "Easy", "P000")
    _pair(f"{seq}/image_left/000000_left.png", f"{seq}/image_right/000000_right.png", h, w, 2, 2)
    os.makedirs(f"{seq}/depth_left", exist_ok=True)
    np.save(f"{seq}/depth_left/000000_left_depth.npy", depth)
    return root, {"abandonedfactory/Easy/P000/image_left/000000_left.png": {"disp": 80.0 / depth, "valid": np.ones((h, w), bool)}}


def make_sintel(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    r = np.full((h, w), 75, np.uint8)  # 4*75 = 300 px: wraps if decoded in uint8 (the MS++ bug)
    g = np.tile(np.arange(w, dtype=np.uint8) * 8, (h, 1))
    b = np.full((h, w), 128, np.uint8)
    d = 4.0 * 75 + g / 64.0 + 128 / 16384.0
    occ = np.zeros((h, w), np.uint8)
    occ[:, -3:] = 255
    tr = os.path.join(root, "training")
    for p in ("clean", "final"):
        _pair(f"{tr}/{p}_left/alley_1/frame_0001.png", f"{tr}/{p}_right/alley_1/frame_0001.png", h, w, 2, 3)
    _png(_mk(f"{tr}/disparities/alley_1/frame_0001.png"), np.stack([r, g, b], -1))
    _png(_mk(f"{tr}/occlusions/alley_1/frame_0001.png"), occ)
    t = {"disp": d.astype(np.float32), "valid": occ == 0}
    return root, {"clean/alley_1/frame_0001.png": t, "final/alley_1/frame_0001.png": t}


def make_fallingthings(root: str, h: int = 12, w: int = 20, fx: float = 768.16) -> Tuple[str, Truth]:
    depth = np.linspace(3000, 20000, h * w).reshape(h, w).astype(np.uint16)
    depth[0, 0] = 0
    truth: Truth = {}
    for sub in ("mixed/kitchen_0", "single/002_master_chef_can_16k/kitchen_0"):
        d = os.path.join(root, *sub.split("/"))
        _pair(f"{d}/000000.left.jpg", f"{d}/000000.right.jpg", h, w, 2, 4)
        _png(_mk(f"{d}/000000.left.depth.png"), depth)
        with open(f"{d}/_camera_settings.json", "w") as f:
            json.dump({"camera_settings": [{"name": "left", "intrinsic_settings": {"fx": fx, "fy": fx}}]}, f)
        disp = np.where(depth > 0, fx * 600.0 / np.maximum(depth, 1), 0)
        truth[f"{sub}/000000.left.jpg"] = {"disp": disp.astype(np.float32), "valid": depth > 0}
    return root, truth


def make_instereo2k(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    raw = (np.arange(h * w).reshape(h, w) * 11 % 5000).astype(np.uint16)
    truth: Truth = {}
    for rel in ("train/part1/scene0", "test/scene9"):
        d = os.path.join(root, *rel.split("/"))
        _pair(f"{d}/left.png", f"{d}/right.png", h, w, 2, 5)
        _png(_mk(f"{d}/left_disp.png"), raw)
        truth[rel] = {"disp": raw / 100.0, "valid": raw > 0}
    return root, truth


def make_vkitti2(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    cm = np.linspace(500, 60000, h * w).reshape(h, w).astype(np.uint16)
    cm[0, :2] = 65535  # sky
    fr = os.path.join(root, "Scene01", "clone", "frames")
    _pair(f"{fr}/rgb/Camera_0/rgb_00000.jpg", f"{fr}/rgb/Camera_1/rgb_00000.jpg", h, w, 2, 6)
    _png(_mk(f"{fr}/depth/Camera_0/depth_00000.png"), cm)
    z = cm / 100.0
    valid = z < 655
    return root, {"Scene01/clone/frames/rgb/Camera_0/rgb_00000.jpg":
                  {"disp": np.where(valid, 725.0087 * 0.532725 / z, 0).astype(np.float32), "valid": valid}}


def make_booster(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "train", "balanced", "Bathroom")
    for i in range(2):
        _pair(f"{sd}/camera_00/im{i}.png", f"{sd}/camera_02/im{i}.png", h, w, 2, 7 + i)
    disp = np.full((h, w), 7.25, np.float32)
    np.save(f"{sd}/disp_00.npy", disp)
    return root, {f"Bathroom/im{a}.png|im{b}.png": {"disp": disp, "valid": np.ones((h, w), bool)} for a in range(2) for b in range(2)}


def make_carla(root: str, h: int = 12, w: int = 20) -> Tuple[str, Truth]:
    sd = os.path.join(root, "trainingF", "Town01_0001")
    _pair(f"{sd}/im0.png", f"{sd}/im1.png", h, w, 2, 8)
    disp = np.full((h, w), 3.5, np.float32)
    write_pfm(f"{sd}/disp0GT.pfm", disp)
    return root, {"Town01_0001": {"disp": disp, "valid": np.ones((h, w), bool)}}


def make_kenburns(root: str, h: int = 12, w: int = 20, fov: float = 60.0) -> Tuple[str, Truth]:
    import OpenEXR  # optional; tests skip when missing

    depth = np.linspace(100, 2000, h * w).reshape(h, w).astype(np.float32)
    sd = os.path.join(root, "asdf-flying")
    _pair(f"{sd}/00001-tl-image.png", f"{sd}/00001-tr-image.png", h, w, 2, 9)
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": depth}).write(f"{sd}/00001-tl-depth.exr")
    with open(f"{sd}/00001-meta.json", "w") as f:
        json.dump({"fltFov": fov}, f)
    focal = 256.0 / np.tan(np.radians(fov) / 2)
    return root, {"asdf-flying/00001-tl-image.png": {"disp": (focal * 40.0 / depth).astype(np.float32), "valid": np.ones((h, w), bool)}}
