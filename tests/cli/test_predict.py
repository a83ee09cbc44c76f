"""The ``monsterpp`` command line, end to end in temporary folders with a fake model."""

from __future__ import annotations

import os
import subprocess
import sys
import types

import numpy as np
import pytest
from PIL import Image

from _support.cli import run_cli
from _support.io import REPO_ROOT, SAMPLE_DIR, FakeLoader, FakeStereoModel, expected_fake_disparity, random_rgb
from monsterpp import cli
from monsterpp.core.errors import CheckpointError
from monsterpp.io.formats import read_pfm, write_image
from monsterpp.io.viz import colorize_disparity


@pytest.fixture
def fake_loader(monkeypatch, tmp_path):
    """A fake model loader for the command line; unpacks to (weights path, list of recorded load calls)."""
    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    return FakeLoader(tmp_path / "fake_weights.pth", lambda: FakeStereoModel(iters=4),
                      lambda path, device, max_disp, model: dict(path=path, device=device, max_disp=max_disp))




def assert_one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("monsterpp: error: ")
    assert "Traceback" not in err
    return lines[0]


def make_pair(left_path, right_path, h=40, w=70, seed=0):
    """Write a random pair (creating folders); returns the left image."""
    left = random_rgb(h, w, seed)
    for path, img in ((left_path, left), (right_path, random_rgb(h, w, seed + 100))):
        os.makedirs(os.path.dirname(path), exist_ok=True)
        write_image(path, img)
    return left


# ---------------------------------------------------------------------------------------- errors
def test_no_weights_uses_the_embedded_default(capsys, monkeypatch, fake_loader, tmp_path):
    _, calls = fake_loader
    default = tmp_path / "embedded.safetensors"
    default.write_bytes(b"read by the fake loader only")
    monkeypatch.setenv("MONSTERPP_DEFAULT_WEIGHTS", str(default))
    monkeypatch.setenv("MONSTERPP_CACHE", str(tmp_path / "state"))  # the licence-shown marker
    left = os.path.join(SAMPLE_DIR, "left.png")
    rc, out, err = run_cli(capsys, fake_loader.load, "predict", "--left", left, "--right", left, "--out", tmp_path / "o")
    assert rc == 0 and [c["path"] for c in calls] == [str(default)]
    assert "Apache License 2.0" in err  # the default's licence, shown the first time


def test_missing_default_weights_say_which_file(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    monkeypatch.setenv("MONSTERPP_DEFAULT_WEIGHTS", str(tmp_path / "monsterpp_tiny.safetensors"))
    left = os.path.join(SAMPLE_DIR, "left.png")
    rc, _, err = run_cli(capsys, None, "predict", "--left", left, "--right", left, "--out", tmp_path / "o")
    assert rc == 2
    assert assert_one_error_line(err) == (
        f"monsterpp: error: the default weights file is missing: {tmp_path / 'monsterpp_tiny.safetensors'} "
        "($MONSTERPP_DEFAULT_WEIGHTS names it); pass --weights PATH or a registered name such as Mix_all_large "
        "(monsterpp weights list)"
    )
    assert not os.path.exists(tmp_path / "o")


def test_missing_weights_file(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv(cli.WEIGHTS_ENV, str(tmp_path / "Mix_all_large.pth"))
    left = os.path.join(SAMPLE_DIR, "left.png")
    rc, _, err = run_cli(capsys, None, "predict", "--left", left, "--right", left, "--out", tmp_path / "o")
    line = assert_one_error_line(err)
    assert rc == 2
    assert line.startswith(f"monsterpp: error: checkpoint not found: {tmp_path / 'Mix_all_large.pth'} (no such file); ")
    assert "Mix_all_large" in line and "Zero_shot" in line and "monsterpp weights list" in line


def test_garbage_checkpoint_through_the_real_loader_is_one_line(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    bad = tmp_path / "Mix_all_large.pth"
    bad.write_bytes(b"this is not a checkpoint")
    left = os.path.join(SAMPLE_DIR, "left.png")
    rc, _, err = run_cli(capsys, None, "predict", "--weights", bad, "--left", left, "--right", left, "--out", tmp_path)
    line = assert_one_error_line(err)
    assert rc == 2 and str(bad) in line


def test_checkpoint_error_from_loader_names_the_file(capsys, monkeypatch, fake_loader, tmp_path):
    weights, _ = fake_loader

    def refuse(path, **kw):
        raise CheckpointError("unexpected key 'foo.weight'")

    left = os.path.join(SAMPLE_DIR, "left.png")
    rc, _, err = run_cli(capsys, refuse, "predict", "--weights", weights, "--left", left, "--right", left, "--out", tmp_path)
    assert rc == 2
    assert assert_one_error_line(err) == (
        f"monsterpp: error: checkpoint {weights} does not fit: unexpected key 'foo.weight'"
    )


def test_unexpected_errors_keep_their_traceback(monkeypatch, fake_loader, tmp_path):
    weights, _ = fake_loader

    def bug(path, **kw):
        raise RuntimeError("a bug, not a user error")

    left = os.path.join(SAMPLE_DIR, "left.png")
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["predict", "--weights", weights, "--left", left, "--right", left, "--out", str(tmp_path)],
                 load_model=bug)


def test_mismatched_pair_sizes(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    write_image(tmp_path / "l.png", random_rgb(40, 50))
    write_image(tmp_path / "r.png", random_rgb(40, 52))
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "l.png",
                         "--right", tmp_path / "r.png", "--out", tmp_path / "o")
    assert rc == 2
    assert assert_one_error_line(err) == (
        f"monsterpp: error: {tmp_path / 'l.png'} and {tmp_path / 'r.png'}: left and right images differ in size: "
        "left is 40x50 (HxW), right is 40x52 (HxW); a rectified stereo pair has two views of the same size"
    )


def test_an_image_declaring_a_size_above_the_pixel_limit_is_one_line(capsys, fake_loader, tmp_path):
    import struct
    import zlib

    weights, _ = fake_loader
    write_image(tmp_path / "r.png", random_rgb(40, 50))
    png = bytearray((tmp_path / "r.png").read_bytes())
    struct.pack_into(">II", png, 16, 9000, 9000)  # IHDR: 81 Mpx declared in a few hundred bytes
    struct.pack_into(">I", png, 29, zlib.crc32(bytes(png[12:29])) & 0xFFFFFFFF)
    (tmp_path / "l.png").write_bytes(bytes(png))
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "l.png",
                         "--right", tmp_path / "r.png", "--out", tmp_path / "o")
    assert rc == 2
    assert assert_one_error_line(err) == (f"monsterpp: error: image {tmp_path / 'l.png'}: declared size 9000x9000 "
                                          "exceeds the 67108864-pixel limit (corrupt header?)")
    assert not (tmp_path / "o").exists() or not os.listdir(tmp_path / "o")


def test_unreadable_image(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    write_image(tmp_path / "l.png", random_rgb(8, 8))
    (tmp_path / "r.png").write_bytes(b"\x89PNG broken")
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "l.png",
                         "--right", tmp_path / "r.png", "--out", tmp_path / "o")
    assert rc == 2
    assert assert_one_error_line(err).startswith(f"monsterpp: error: cannot read image {tmp_path / 'r.png'}: ")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--left", "NOPE/l.png", "--right", "NOPE/r.png"], "monsterpp: error: --left NOPE/l.png: no such file or folder"),
        (["--left", "{d}/*.png", "--right", "{d}/*.jpg"], "monsterpp: error: --right {d}/*.jpg matches no image files"),
        (["--left", "{d}/a*.png", "--right", "{d}/*.png"],
         "monsterpp: error: --left matches 1 images but --right matches 2; "
         "pairs are matched in sorted order, so the counts must agree"),
        (["--left", "{d}/a.png", "--right", "{d}/b.png", "--out", "{d}"],
         "monsterpp: error: writing {d}/a.png would overwrite an input image; choose another --out"),
        (["--left", "{d}/a.png", "--right", "{d}/b.png", "--device", "cuda:0"], None),
    ],
)
def test_input_resolution_errors(capsys, fake_loader, tmp_path, argv, message):
    weights, calls = fake_loader
    d = str(tmp_path)
    write_image(tmp_path / "a.png", random_rgb(8, 8))
    write_image(tmp_path / "b.png", random_rgb(8, 8))
    argv = [a.format(d=d) for a in argv]
    if "--out" not in argv:
        argv += ["--out", os.path.join(d, "o")]
    if message is None:  # --device cuda on a machine without one
        import torch

        if torch.cuda.is_available():
            pytest.skip("this machine has CUDA")
        message = "monsterpp: error: --device cuda:0 was requested, but this PyTorch build sees no CUDA GPU"
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, *argv)
    assert rc == 2
    assert assert_one_error_line(err) == message.format(d=d)
    assert calls == []  # inputs are checked before any model is loaded


def test_bad_iters_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["predict", "--left", "a", "--right", "b", "--iters", "0"])
    assert info.value.code == 2
    assert "--iters: expected a positive integer, got 0" in capsys.readouterr().err


# -------------------------------------------------------------------------------------- outputs
def test_predict_writes_pfm_png_and_colour(capsys, fake_loader, tmp_path):
    weights, calls = fake_loader
    left = random_rgb(45, 70, seed=5)
    write_image(tmp_path / "scene.png", left)
    write_image(tmp_path / "scene_r.png", random_rgb(45, 70, seed=6))
    out = tmp_path / "out"
    rc, stdout, _ = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "scene.png",
                            "--right", tmp_path / "scene_r.png", "--out", out, "--iters", 6, "--max-disp", 128,
                            "--device", "cpu", "--save-npy")
    assert rc == 0
    assert stdout.strip() == f"monsterpp: wrote 1 disparity map to {out}"
    assert calls == [dict(path=weights, device=__import__("torch").device("cpu"), max_disp=128)]
    assert sorted(os.listdir(out)) == ["scene.npy", "scene.pfm", "scene.png", "scene_color.png"]

    expected = expected_fake_disparity(left, iters=6)
    np.testing.assert_array_equal(read_pfm(out / "scene.pfm"), expected)
    np.testing.assert_array_equal(np.load(out / "scene.npy"), expected)
    png = Image.open(out / "scene.png")
    assert png.mode == "I;16"
    np.testing.assert_array_equal(np.asarray(png), np.clip(np.rint(expected.astype(np.float64) * 256), 1, 65535))
    np.testing.assert_array_equal(np.asarray(Image.open(out / "scene_color.png")), colorize_disparity(expected))


def test_predict_env_weights_and_no_color(capsys, fake_loader, monkeypatch, tmp_path):
    weights, calls = fake_loader
    monkeypatch.setenv(cli.WEIGHTS_ENV, weights)
    rc, _, _ = run_cli(capsys, fake_loader.load, "predict", "--left", os.path.join(SAMPLE_DIR, "left.png"),
                       "--right", os.path.join(SAMPLE_DIR, "right.png"), "--out", tmp_path / "o", "--no-color")
    assert rc == 0 and calls[0]["path"] == weights and calls[0]["max_disp"] is None
    assert sorted(os.listdir(tmp_path / "o")) == ["left.pfm", "left.png"]
    assert read_pfm(tmp_path / "o" / "left.pfm").shape == (256, 512)


def test_folders_are_paired_by_file_name(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    lefts = {}
    for i, name in enumerate(["000010_10.png", "000002_10.png"]):
        lefts[name] = make_pair(tmp_path / "image_2" / name, tmp_path / "image_3" / name, seed=i)
    rc, stdout, _ = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "image_2",
                            "--right", tmp_path / "image_3", "--out", tmp_path / "o", "--no-color")
    assert rc == 0 and "wrote 2 disparity maps" in stdout
    for name, left in lefts.items():
        np.testing.assert_array_equal(read_pfm(tmp_path / "o" / name.replace(".png", ".pfm")),
                                      expected_fake_disparity(left))


def test_folders_with_different_names_are_refused(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    make_pair(tmp_path / "L" / "a.png", tmp_path / "R" / "b.png")
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "L",
                         "--right", tmp_path / "R", "--out", tmp_path / "o")
    assert rc == 2
    assert assert_one_error_line(err) == (
        f"monsterpp: error: --left {tmp_path / 'L'} and --right {tmp_path / 'R'} must hold the same file names, "
        f"but a.png is only in {tmp_path / 'L'}"
    )


def test_globs_keep_scene_folders_so_outputs_do_not_collide(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    lefts = {}
    for i, scene in enumerate(["Adirondack", "Jadeplant"]):  # the Middlebury layout: SCENE/im0.png, im1.png
        lefts[scene] = make_pair(tmp_path / scene / "im0.png", tmp_path / scene / "im1.png", seed=10 + i)
    rc, _, _ = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", f"{tmp_path}/*/im0.png",
                       "--right", f"{tmp_path}/*/im1.png", "--out", tmp_path / "o")
    assert rc == 0
    for scene, left in lefts.items():
        assert sorted(os.listdir(tmp_path / "o" / scene)) == ["im0.pfm", "im0.png", "im0_color.png"]
        np.testing.assert_array_equal(read_pfm(tmp_path / "o" / scene / "im0.pfm"), expected_fake_disparity(left))


def test_two_left_images_with_one_output_name_are_refused(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    make_pair(tmp_path / "L" / "x.png", tmp_path / "R" / "1.png")
    make_pair(tmp_path / "L" / "x.jpg", tmp_path / "R" / "2.png")
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--left", tmp_path / "L",
                         "--right", f"{tmp_path}/R/*", "--out", tmp_path / "o")
    assert rc == 2 and "would both be written as 'x'; rename one of them" in assert_one_error_line(err)


# ---------------------------------------------------------------------------------- subcommands
def test_subcommand_modules_register_and_placeholders(capsys, monkeypatch):
    seen = {}
    plugin = types.ModuleType("fake_monsterpp_plugin")

    def run_evaluate(args, ctx):
        seen["split"] = args.split
        return 0

    def add_parser(subparsers):
        p = subparsers.add_parser("evaluate", help="fake")
        p.add_argument("--split", default="val")
        p.set_defaults(func=run_evaluate)

    plugin.add_parser = add_parser
    monkeypatch.setitem(sys.modules, "fake_monsterpp_plugin", plugin)

    def needs_a_missing_dependency():
        err = ModuleNotFoundError("No module named 'onnxruntime'")
        err.name = "onnxruntime"
        raise err

    subcommands = {"evaluate": "fake_monsterpp_plugin", "export": "monsterpp.no_such_subpackage.cli",
                   "train": needs_a_missing_dependency}
    assert cli.main(["evaluate", "--split", "test"], subcommands=subcommands) == 0 and seen["split"] == "test"

    rc = cli.main(["train", "--anything"], subcommands=subcommands)
    assert rc == 2
    assert assert_one_error_line(capsys.readouterr().err) == (
        "monsterpp: error: monsterpp train needs the Python module 'onnxruntime', which is not installed; "
        "install the extras with: pip install -e '.[dev,export,eval,train,video,app,docs,ros,ros2,deploy]'"
    )
    with pytest.raises(SystemExit):  # a subcommand whose module does not exist is simply not there
        cli.main(["export"], subcommands=subcommands)
    assert "invalid choice: 'export'" in capsys.readouterr().err


def test_console_entry_point_runs_without_traceback(tmp_path):
    env = dict(os.environ)
    env.pop(cli.WEIGHTS_ENV, None)
    env["MONSTERPP_DEFAULT_WEIGHTS"] = str(tmp_path / "absent.safetensors")
    left = os.path.join(SAMPLE_DIR, "left.png")
    proc = subprocess.run([sys.executable, "-m", "monsterpp.cli", "predict", "--left", left, "--right", left,
                           "--out", str(tmp_path)], capture_output=True, text=True, env=env, cwd=REPO_ROOT,
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith("monsterpp: error: the default weights file is missing") and "Traceback" not in proc.stderr


def test_predict_with_a_real_random_weight_rt_checkpoint(capsys, monkeypatch, tmp_path):
    """The real loader and model behind the CLI: an official-layout RT-MonSter++ file, random weights."""
    import torch
    from _support.parity import official_state_dict  # the deterministic official-layout weights

    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    torch.save(official_state_dict("rt_vits", 0), tmp_path / "Zero_shot.pth")
    for side in ("left", "right"):  # a crop that needs padding on both axes
        img = np.asarray(Image.open(os.path.join(SAMPLE_DIR, f"{side}.png")))[:70, :100]
        write_image(tmp_path / f"{side}.png", np.ascontiguousarray(img))
    rc, _, err = run_cli(capsys, None, "predict", "--weights", tmp_path / "Zero_shot.pth", "--left", tmp_path / "left.png",
                         "--right", tmp_path / "right.png", "--out", tmp_path / "o", "--iters", 4, "--device", "cpu")
    assert rc == 0, err
    disp = read_pfm(tmp_path / "o" / "left.pfm")
    assert disp.shape == (70, 100) and np.isfinite(disp).all()
    assert np.asarray(Image.open(tmp_path / "o" / "left_color.png")).shape == (70, 100, 3)


def test_until_and_time_budget_on_the_command_line(capsys, monkeypatch, tmp_path):
    """``--until`` and ``--time-budget`` reach the predictor: the default model's disparity with a threshold no
    update reaches is the one of its first stereo step and the mutual ones; RT-MonSter++ refuses them."""
    import torch

    import monsterpp
    from _support.parity import official_state_dict

    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    left = os.path.join(SAMPLE_DIR, "left.png")
    right = os.path.join(SAMPLE_DIR, "right.png")
    model = monsterpp.load_model("default")
    mutual = model.config.mutual_iters
    rc, _, err = run_cli(capsys, None, "predict", "--left", left, "--right", right, "--out", tmp_path / "u",
                         "--iters", 12, "--until", "1e9")
    assert rc == 0, err
    want = monsterpp.predict(model, left, right, iters=mutual + 1)
    np.testing.assert_allclose(read_pfm(tmp_path / "u" / "left.pfm"), want, atol=1e-4)
    rc, _, err = run_cli(capsys, None, "predict", "--left", left, "--right", right, "--out", tmp_path / "t",
                         "--iters", 12, "--time-budget", "0.001")
    assert rc == 0, err
    want = monsterpp.predict(model, left, right, iters=mutual)  # no stereo step fits: the mutual ones only
    np.testing.assert_allclose(read_pfm(tmp_path / "t" / "left.pfm"), want, atol=1e-4)
    torch.save(official_state_dict("rt_vits", 0), tmp_path / "rt.pth")
    rc, _, err = run_cli(capsys, None, "predict", "--weights", tmp_path / "rt.pth", "--left", left, "--right", right,
                         "--out", tmp_path / "rt", "--until", "0.1")
    assert rc != 0
    assert assert_one_error_line(err) == ("monsterpp: error: --until applies to models whose iterations are chosen "
                                          "at run time (MonSter++); RTMonSter runs a fixed schedule")
    assert not (tmp_path / "rt" / "left.pfm").exists()
