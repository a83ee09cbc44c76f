"""The command snapshot: every command's files and printed lines on generated inputs (fake model, runtime
torch), as recorded in ``tests/fixtures/snapshot/commands.json``.

:func:`run_commands` runs the commands into a folder and returns what they did; :func:`describe` turns a
file into its sha256 and, for the numeric formats, the statistics a machine with other float kernels
compares within a tolerance. ``MONSTERPP_WRITE_SNAPSHOT=1 pytest tests/test_snapshot.py`` rewrites the
record (only do that when an output is meant to change, and say so in the commit).
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

import numpy as np

from _support.camera import render_raw_rig, write_opencv_yaml
from _support.io import FakeLoader, FakeStereoModel
from monsterpp import cli
from monsterpp.io.formats import write_image
from monsterpp.testing.layouts import stereo_pair

SNAPSHOT = Path(__file__).resolve().parents[1] / "fixtures" / "snapshot" / "commands.json"

# What differs between runs of the same code on the same machine: durations and rates.
_TIMING = re.compile(r"\d+(\.\d+)?\s*(s|ms|pairs/s|frames/s|it/s)\b")


class SnapshotFake(FakeStereoModel):
    """:class:`FakeStereoModel` with confidence (red / 255) and a warm start that shows in the output
    (``+ 0.25 * init``): elementwise arithmetic only, so every CPU computes the same bits."""

    supports_confidence = True

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, return_confidence=False,
                init_disp=None):
        disp = super().forward(left, right, iters=iters, test_mode=test_mode, max_disp=max_disp)
        if init_disp is not None:
            disp = disp + 0.25 * init_disp
        return (disp, left[:, :1] / 255.0) if return_confidence else disp


def _pairs_folder(root: Path, n: int, h: int, w: int, seed: int) -> Dict[str, Path]:
    for side in ("left", "right"):
        (root / side).mkdir(parents=True, exist_ok=True)
    for k in range(n):
        left, right = stereo_pair(h, w, 2 + k, seed + k)
        write_image(root / "left" / f"p{k}.png", left)
        write_image(root / "right" / f"p{k}.png", right)
    return {"left": root / "left", "right": root / "right"}


def _rig(root: Path) -> Dict[str, Path]:
    rig = render_raw_rig(192, 320)
    root.mkdir(parents=True, exist_ok=True)
    yml = root / "rig.yml"
    write_opencv_yaml(yml, K1=rig["K1"], D1=rig["D1"].reshape(1, -1), K2=rig["K2"], D2=rig["D2"].reshape(1, -1),
                      R=rig["R"], T=rig["T"].reshape(3, 1), image_width=320, image_height=192)
    write_image(root / "left.png", rig["left"])
    write_image(root / "right.png", rig["right"])
    return {"left": root / "left.png", "right": root / "right.png", "yml": yml}


def _commands(root: Path, weights: str) -> List[tuple]:
    """``(name, argv)`` of every command, with their inputs generated under ``root/inputs``."""
    from monsterpp.testing.bags import stereo_sequence_bag

    inp = root / "inputs"
    pairs = _pairs_folder(inp / "pairs", 2, 40, 56, seed=3)
    rig = _rig(inp / "rig")
    seq = _pairs_folder(inp / "seq", 3, 48, 64, seed=9)
    bag, _ = stereo_sequence_bag(str(inp / "drive"), "ros2", n=3, h=32, w=48)
    out = root / "out"
    w = ["--weights", weights]
    topics = ["--bag", bag, "--left-topic", "/cam/left/image_raw", "--right-topic", "/cam/right/image_raw"]
    return [
        ("pairs", ["predict", *w, "--left", pairs["left"], "--right", pairs["right"], "--out", out / "pairs",
                   "--confidence", "--focal", "50", "--baseline", "0.2", "--doffs", "1.5", "--save-npy"]),
        ("pairs-resume", ["predict", *w, "--left", pairs["left"], "--right", pairs["right"], "--out",
                          out / "pairs", "--skip-existing", "--confidence", "--focal", "50", "--baseline", "0.2",
                          "--doffs", "1.5", "--save-npy"]),
        ("rectify", ["predict", *w, "--left", rig["left"], "--right", rig["right"], "--out", out / "rectify",
                     "--rectify", rig["yml"], "--confidence"]),
        ("video", ["predict", *w, "--video", seq["left"], seq["right"], "--out", out / "video", "--warm-start",
                   "--save-frames"]),
        ("bag-files", ["predict", *w, *topics, "--out", out / "bag-files", "--confidence", "--warm-start"]),
        ("bag-out", ["predict", *w, *topics, "--out-bag", out / "bag-out" / "disp", "--confidence",
                     "--out-points"]),
        ("demo", ["demo", *w, "--left", pairs["left"] / "p0.png", "--right", pairs["right"] / "p0.png",
                  "--out", out / "demo", "--device", "cpu"]),
    ]


def _clean(text: str, root: Path) -> List[str]:
    text = text.replace(str(root), "<root>")
    lines = [_TIMING.sub("<time>", ln.rstrip()) for ln in text.splitlines()]
    return [ln for ln in lines if ln and "\r" not in ln]


def _bag_messages(path: Path) -> Dict[str, Any]:
    """A bag's messages (topic, type, stamp, serialised bytes' sha256): its storage files hold the
    writer's clock and version, which no command controls."""
    from rosbags.highlevel import AnyReader

    digest = hashlib.sha256()
    count = 0
    with AnyReader([path]) as reader:
        for conn, t, raw in reader.messages():
            digest.update(f"{conn.topic} {conn.msgtype} {t} ".encode())
            digest.update(hashlib.sha256(raw).digest())
            count += 1
    return {"messages": count, "sha256": digest.hexdigest()}


def describe(path: Path) -> Dict[str, Any]:
    """A file as the snapshot records it: ``sha256`` and, for arrays, ``shape`` and ``stats``
    (finite count, mean, min, max)."""
    from monsterpp.io.formats import read_pfm

    entry: Dict[str, Any] = {"sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    arr: Optional[np.ndarray] = None
    if path.suffix == ".pfm":
        arr = read_pfm(str(path))
    elif path.suffix == ".npy":
        arr = np.load(str(path), allow_pickle=False)
    elif path.suffix == ".png":
        from PIL import Image

        with Image.open(path) as im:
            arr = np.asarray(im)
    if arr is not None:
        a = np.asarray(arr, dtype=np.float64)
        fin = a[np.isfinite(a)]
        entry["shape"] = list(a.shape)
        entry["stats"] = [int(fin.size)] + ([float(fin.mean()), float(fin.min()), float(fin.max())] if fin.size
                                            else [0.0, 0.0, 0.0])
    return entry


def _files(folder: Path) -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    bags = set()
    for p in sorted(folder.rglob("*")):
        if (p / "metadata.yaml").is_file():
            bags.add(p)
            out[str(p.relative_to(folder)) + "/"] = _bag_messages(p)
    for p in sorted(folder.rglob("*")):
        if p.is_file() and not any(b in p.parents for b in bags):
            out[str(p.relative_to(folder))] = describe(p)
    return out


def run_commands(root: Path, capsys: Any, make: Callable[[], Any] = SnapshotFake) -> Dict[str, Any]:
    """Run every command of the snapshot under ``root``; ``{name: {argv, rc, stdout, stderr, files}}``."""
    fake = FakeLoader(root / "w.pth", make)
    record: Dict[str, Any] = {}
    for name, argv in _commands(root, fake[0]):
        capsys.readouterr()
        rc = cli.main([str(a) for a in argv], load_model=fake.load)
        out, err = capsys.readouterr()
        record[name] = {"argv": _clean(" ".join(str(a) for a in argv), root), "rc": rc,
                        "stdout": _clean(out, root), "stderr": _clean(err, root)}
        if name == "pairs":  # the resumed run then redoes the pair whose marker is gone
            os.remove(root / "out" / "pairs" / "p1.pfm")
    from monsterpp.app import estimate
    from monsterpp.io.formats import read_image

    pairs = root / "inputs" / "pairs"
    estimate(make(), read_image(pairs / "left" / "p0.png"), read_image(pairs / "right" / "p0.png"), focal_px=50.0,
             baseline=0.2, out_dir=str(root / "out" / "app"))
    record["files"] = _files(root / "out")
    return record


def cpu_signature() -> str:
    """The CPU model and the vector extensions that choose torch's float kernels: files of the real model are
    byte-identical only between runs on one signature."""
    model, flags = "", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and not model:
                    model = value.strip()
                elif key.strip() == "flags" and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    isa = sorted(flags & {"avx2", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile", "fma"})
    return f"{model} [{' '.join(isa)}]"


def run_default_model(root: Path, capsys: Any) -> Dict[str, Any]:
    """The embedded default model (real weights, runtime torch) through ``predict`` on a pair and a
    warm-started three-frame sequence, four iterations each (the default schedule's mutual steps)."""
    inp = root / "inputs"
    pairs = _pairs_folder(inp / "pairs", 1, 48, 64, seed=3)
    seq = _pairs_folder(inp / "seq", 3, 48, 64, seed=9)
    out = root / "out"
    record: Dict[str, Any] = {"cpu": cpu_signature()}
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the split of a reduction over threads changes its last bits
    try:
        _run_default(record, pairs, seq, out, root, capsys)
    finally:
        torch.set_num_threads(threads)
    record["files"] = _files(out)
    return record


def _run_default(record: Dict[str, Any], pairs: Dict[str, Path], seq: Dict[str, Path], out: Path, root: Path,
                 capsys: Any) -> None:
    for name, argv in (("pairs", ["predict", "--left", pairs["left"], "--right", pairs["right"], "--out",
                                  out / "pairs", "--iters", "4", "--confidence", "--device", "cpu"]),
                       ("video", ["predict", "--video", seq["left"], seq["right"], "--out", out / "video",
                                  "--iters", "4", "--warm-start", "--save-frames", "--device", "cpu"])):
        capsys.readouterr()
        rc = cli.main([str(a) for a in argv])
        got, err = capsys.readouterr()
        record[name] = {"rc": rc, "stdout": _clean(got, root), "stderr": _clean(err, root)}
