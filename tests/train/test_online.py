"""Adaptation while streaming: steps between frames on the predictor's model, the time share, saving on
Ctrl-C, the eager runtime only, a diverging rate stopped."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import monsterpp
from monsterpp.core.errors import InputError
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.stream.sources import ArrayFrames, Source
from monsterpp.train.online import OnlineAdapter, OnlineOptions

CROP = (96, 160)


@pytest.fixture(scope="module")
def pairs():
    return [(s["left"], s["right"]) for s in (render_stereo_pair(96, 160, seed=k, max_disp=24.0) for k in range(4))]


def _changed(model) -> list:
    default = monsterpp.load_model("default").state_dict()
    return [k for k, v in model.state_dict().items() if not torch.equal(v, default[k])]


def test_a_stream_adapts_between_frames_and_saves_the_weights_when_it_ends(tmp_path, pairs):
    said = []
    adapter = OnlineAdapter(OnlineOptions(save_to=str(tmp_path / "a.safetensors"), every=1, crop=CROP, lr=5e-5),
                            say=said.append)
    stream = monsterpp.Stream(ArrayFrames(pairs), "default", adapt=adapter)
    first = [r.disparity for r in monsterpp.Stream(ArrayFrames(pairs[:1]), "default")][0]
    results = [r.disparity for r in stream]
    assert adapter.steps == adapter.frames == 4 and np.isfinite(adapter.last_loss)
    assert np.array_equal(results[0], first)  # the first frame ran before any step
    assert (tmp_path / "a.safetensors").is_file() and said[-1].startswith("saved the weights adapted in 4 steps")
    loaded = monsterpp.load_model(str(tmp_path / "a.safetensors"))
    assert _changed(loaded) and all(torch.equal(v, stream.predictor.model.state_dict()[k])
                                    for k, v in loaded.state_dict().items())
    assert not any(k.startswith("mono.encoder") for k in _changed(loaded))


class _Interrupted(Source):
    """Three frames, then Ctrl-C."""

    def __init__(self, pairs):
        self.frames = list(pairs[:3])

    def __iter__(self):
        yield from ArrayFrames(self.frames)
        raise KeyboardInterrupt


def test_ctrl_c_saves_the_adapted_weights(tmp_path, pairs):
    path = tmp_path / "b.safetensors"
    adapter = OnlineAdapter(OnlineOptions(save_to=str(path), every=1, crop=CROP, lr=5e-5))
    with pytest.raises(KeyboardInterrupt):
        monsterpp.Stream(_Interrupted(pairs), "default", adapt=adapter).run()
    assert adapter.steps == 3 and path.is_file()
    assert _changed(monsterpp.load_model(str(path)))
    assert not list(tmp_path.glob("*.tmp*"))  # written atomically


def test_graph_runtimes_refuse_to_adapt(pairs):
    with pytest.raises(InputError, match=r"runs on the eager runtime \(torch\); onnxruntime's graphs would be exported "
                                         "again after every step"):
        monsterpp.Stream(ArrayFrames(pairs), "default", runtime="onnxruntime", adapt=OnlineAdapter())


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _policy(options: OnlineOptions, frames: int, step_s: float, frame_s: float):
    """The steps an adapter takes over ``frames`` frames of ``frame_s`` each when a step takes ``step_s``."""
    clock = _Clock()
    adapter = OnlineAdapter(options, clock=clock)
    taken = []

    def step():
        clock.t += step_s
        adapter.seconds += step_s
        adapter.steps += 1
        adapter._since = 0
        taken.append(adapter.frames)

    adapter.step = step
    result = type("R", (), {"left": None, "right": None})()
    for _ in range(frames):
        clock.t += frame_s
        adapter.observe(result)
    return adapter, taken, clock.t


def test_steps_come_every_n_frames_or_within_the_time_share():
    _, taken, _ = _policy(OnlineOptions(every=3), 10, 0.5, 1.0)
    assert taken == [3, 6, 9]
    adapter, taken, total = _policy(OnlineOptions(share=0.4), 60, 1.5, 1.0)
    assert 0.35 <= adapter.seconds / total <= 0.45  # the output rate stays near 1 - share of the plain one
    assert len(taken) > 10
    with pytest.raises(InputError, match="time share"):
        OnlineOptions(share=1.5).check()


def test_a_diverging_rate_stops_adapting_and_restores_finite_weights(pairs):
    said = []
    adapter = OnlineAdapter(OnlineOptions(every=1, crop=CROP, lr=1.0), say=said.append)
    results = [r.disparity for r in monsterpp.Stream(ArrayFrames(pairs * 2), "default", adapt=adapter)]
    assert adapter.stopped is not None and said == [adapter.stopped]
    assert adapter.stopped.startswith("adaptation stopped after ")
    assert np.isfinite(results[-1]).all()  # the restored weights predict
