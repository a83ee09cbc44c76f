"""``adapt``: the shipped default adapts to a few generated unlabelled pairs; the safety rule; resuming;
nothing reads a label."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

import monsterpp
from monsterpp.core.errors import InputError
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.stream.frames import StereoFrame
from monsterpp.stream.sources import Source
from monsterpp.train.adapt import adapt
from monsterpp.train.frames import FrameSettings

SMALL = ["augment.crop_size=96,160", "val.every=0", "train.batch_size=1", "optim.lr=5e-5"]
SETTINGS = FrameSettings(held_share=0.34)


class LabelledScenes(Source):
    """Generated pairs whose ground truth is on every frame, behind attributes that fail the test if read."""

    def __init__(self, n: int) -> None:
        self.frames = [render_stereo_pair(96, 160, seed=s, max_disp=24.0) for s in range(n)]

    def __iter__(self):
        for k, scene in enumerate(self.frames):
            yield _LabelledFrame(k, f"{k:06d}", scene["left"], scene["right"], item=_Truth(scene))


class _Truth:
    def __init__(self, scene):
        self._scene = scene

    def __getattr__(self, name):
        raise AssertionError(f"adaptation read the ground truth ({name})")

    def __getitem__(self, key):
        raise AssertionError(f"adaptation read the ground truth ({key})")


class _LabelledFrame(StereoFrame):
    @property
    def disparity(self):
        raise AssertionError("adaptation read the ground truth")


@pytest.fixture
def no_label_readers(monkeypatch):
    """Every reader of disparity ground truth fails if called (the pseudo-labels are read another way); the
    one labelled data allowed is the rehearsal part's generated scenes of the default's training domain."""
    import monsterpp.data.datasets as datasets
    import monsterpp.io.formats as formats

    def refuse(*a, **k):
        raise AssertionError("adaptation read a ground-truth file")

    build = datasets.build_dataset
    built = []

    def generated_only(name, *a, **k):
        if name != "synthetic_rich":
            raise AssertionError(f"adaptation built the labelled dataset {name!r}")
        built.append(name)
        return build(name, *a, **k)

    monkeypatch.setattr(formats, "read_pfm", refuse)
    monkeypatch.setattr(datasets, "build_dataset", generated_only)
    return built


def test_the_default_adapts_to_unlabelled_pairs_and_the_result_loads_and_predicts(tmp_path, no_label_readers):
    # without rehearsal: ten steps of the unsupervised loss alone must lower its held-back value
    result = adapt(LabelledScenes(6), str(tmp_path), steps=10, settings=SETTINGS,
                   overrides=SMALL + ["loss.rehearse_weight=0"], description="six generated pairs")
    s = result.summary
    assert result.improved and s["objective_after"]["objective"] < s["objective_before"]["objective"]
    assert result.path == str(tmp_path / "model.safetensors") and os.path.isfile(result.path)
    assert result.message.startswith("adapted default in 10 steps: held-back objective ")
    assert s["steps"] == 10 and s["frames"]["train"] == 4 and s["frames"]["held"] == 2
    assert [row[0] for row in s["curves"]["loss"]] == [10]  # one line per log.every=10 steps
    assert json.load(open(tmp_path / "summary.json"))["result"] == result.path
    run = json.load(open(tmp_path / "config.json"))
    assert [p["dataset"] for p in run["data"]["train"]] == ["frames"] and no_label_readers == []
    model = monsterpp.load_model(result.path)
    default = monsterpp.load_model("default")
    changed = [k for k, v in model.state_dict().items() if not torch.equal(v, default.state_dict()[k])]
    assert changed and not any(k.startswith("mono.encoder") for k in changed)  # the frozen encoder stayed
    left, right = LabelledScenes(1).frames[0]["left"], LabelledScenes(1).frames[0]["right"]
    disp = monsterpp.predict(model, left, right)
    assert disp.shape == (96, 160) and np.isfinite(disp).all()


def test_a_model_that_does_not_improve_is_not_written(tmp_path):
    frames = [(s["left"], s["right"]) for s in LabelledScenes(3).frames]
    result = adapt(frames, str(tmp_path), steps=2, settings=FrameSettings(held_share=0.5),
                   overrides=SMALL[:-1] + ["optim.lr=3e-3"])  # a rate that spoils the weights
    assert not result.improved and result.path is None
    assert not os.path.exists(tmp_path / "model.safetensors")
    assert result.message.startswith("the adapted model does not lower the held-back objective (")
    assert result.message.endswith("so it is not written: keep using default")
    assert json.load(open(tmp_path / "summary.json"))["improved"] is False


def test_a_run_that_diverges_stops_in_one_line_and_writes_no_model(tmp_path):
    from monsterpp.train.trainer import TrainingDiverged

    frames = [(s["left"], s["right"]) for s in LabelledScenes(3).frames]
    with pytest.raises(TrainingDiverged, match=r"step \d+: the loss or the model's predictions are not finite"):
        adapt(frames, str(tmp_path), steps=3, settings=FrameSettings(held_share=0.5),
              overrides=SMALL[:-1] + ["optim.lr=1.0"])
    assert not os.path.exists(tmp_path / "model.safetensors")


def test_a_run_resumes_from_its_checkpoints_and_a_second_start_is_refused(tmp_path, no_label_readers):
    frames = [(s["left"], s["right"]) for s in LabelledScenes(3).frames]
    kw = dict(settings=FrameSettings(held_share=0.5), overrides=SMALL + ["ckpt.every=2"])
    adapt(frames, str(tmp_path), steps=2, **kw)
    # half of each epoch replays labelled generated scenes: as many as the frames to adapt on, at the crop size
    run = json.load(open(tmp_path / "config.json"))
    (rehearsal,) = [p["args"] for p in run["data"]["train"] if p.get("rehearse")]
    frames_to_adapt_on = json.load(open(tmp_path / "frames" / "frames.json"))["train"]
    assert rehearsal["length"] == len(frames_to_adapt_on) == 2
    assert rehearsal["height"] == [96, 96] and rehearsal["width"] == [160, 160]
    assert rehearsal["max_disp"] == pytest.approx([5.0, 80.0])  # the recipe's 12-192 px at 384 px wide
    assert set(no_label_readers) == {"synthetic_rich"}
    with pytest.raises(InputError, match="holds an adaptation run already"):
        adapt(frames, str(tmp_path), steps=4, **kw)
    again = adapt(frames, str(tmp_path), steps=4, resume=True, **kw)
    assert again.summary["steps"] == 4
    assert json.load(open(tmp_path / "baseline.json"))["weights"] == "default"  # measured once
    with pytest.raises(InputError, match="nothing to resume"):
        adapt(frames, str(tmp_path / "new"), steps=2, resume=True, **kw)
