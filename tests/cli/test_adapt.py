"""``monsterpp adapt`` and ``predict --adapt`` end to end on generated pairs, and their one-line refusals."""

from __future__ import annotations

import json
import os

import pytest

from _support.cli import one_error, run_cli
from _support.io import FakeLoader, FakeStereoModel
from monsterpp import cli
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.io.formats import write_image

SMALL = ["augment.crop_size=64,96", "val.every=0", "train.batch_size=1", "optim.lr=5e-5"]


@pytest.fixture
def recording(tmp_path):
    """Three generated pairs as left/ and right/ image folders (a sequence, as a camera records one)."""
    for k in range(3):
        s = render_stereo_pair(64, 96, seed=k, max_disp=16.0)
        for side in ("left", "right"):
            os.makedirs(tmp_path / side, exist_ok=True)
            write_image(tmp_path / side / f"{k:04d}.png", s[side])
    return tmp_path


@pytest.fixture
def fake_loader(monkeypatch, tmp_path):
    monkeypatch.delenv(cli.WEIGHTS_ENV, raising=False)
    return FakeLoader(tmp_path / "fake_weights.pth", lambda: FakeStereoModel(iters=4),
                      lambda path, device, max_disp, model: dict(path=path))


def test_adapt_writes_its_summary_and_says_what_became_of_the_model(capsys, recording):
    out = recording / "adapted"
    rc, stdout, err = run_cli(capsys, None, "adapt", "--left", recording / "left", "--right", recording / "right",
                              "--out", out, "--steps", "2", "--held-share", "0.5", *SMALL)
    assert rc == 0, err
    last = stdout.strip().splitlines()[-1]
    summary = json.load(open(out / "summary.json"))
    assert summary["steps"] == 2 and summary["frames"]["train"] + summary["frames"]["held"] == 3
    assert summary["frames"]["source"].startswith("pairs ") and summary["cpu"]
    if summary["improved"]:
        assert last == f"monsterpp adapt: adapted default in 2 steps: held-back objective " \
                       f"{summary['objective_before']['objective']:.4f} -> {summary['objective_after']['objective']:.4f}" \
                       f"; wrote {out / 'model.safetensors'}"
    else:
        assert "so it is not written: keep using default" in last and not (out / "model.safetensors").exists()
    assert "monsterpp adapt: 2 frames to adapt on, 1 held back (96x64" in err


def test_adapt_refuses_bad_inputs_in_one_line(capsys, tmp_path, recording):
    rc, _, err = run_cli(capsys, None, "adapt", "--out", tmp_path / "o")
    assert rc == 2 and "give one input: --left and --right" in one_error(err)
    rc, _, err = run_cli(capsys, None, "adapt", "--left", recording / "left", "--out", tmp_path / "o")
    assert rc == 2 and "--left and --right go together" in one_error(err)
    rc, _, err = run_cli(capsys, None, "adapt", "--left", recording / "left", "--right", recording / "right",
                         "--out", tmp_path / "o", "--left-topic", "/l")
    assert rc == 2 and "apply to --bag only" in one_error(err)


def test_predict_adapts_a_recording_as_it_streams_and_saves_the_weights(capsys, recording):
    out = recording / "out"
    rc, _, err = run_cli(capsys, None, "predict", "--video", recording / "left", recording / "right", "--out", out,
                         "--adapt", "--adapt-every", "1")
    assert rc == 0, err
    path = out / "adapted.safetensors"
    assert path.is_file() and f"saved the weights adapted in 3 steps over 3 frames to {path}" in err
    assert "monsterpp: adapted in 3 steps over 3 frames" in err
    import monsterpp

    assert monsterpp.load_model(str(path)).config.variant == "monster"


def test_predict_refuses_to_adapt_image_pairs_and_graph_runtimes(capsys, fake_loader, recording):
    left = recording / "left" / "0000.png"
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--left", left, "--right", left, "--out",
                         recording / "o", "--adapt")
    assert rc == 2 and "--adapt applies to --video, --bag and --camera" in one_error(err)
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--video", recording / "left", recording / "right",
                         "--out", recording / "o", "--adapt", "--runtime", "onnxruntime")
    assert rc == 2 and "runs on the eager runtime (torch); onnxruntime's graphs" in one_error(err)
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--video", recording / "left", recording / "right",
                         "--out", recording / "o", "--adapt-every", "2")
    assert rc == 2 and "--adapt-out and --adapt-every go with --adapt" in one_error(err)
