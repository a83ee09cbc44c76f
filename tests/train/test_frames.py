"""Unlabelled frames for adaptation: sampling a source, pseudo-labels, the held-back share, the folder."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from monsterpp.core.errors import InputError
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.io.formats import write_image
from monsterpp.methods import SGBMPredictor
from monsterpp.stream.sources import ArrayFrames, PairFiles, Source, VideoFrames
from monsterpp.train.frames import FrameCrop, FrameSet, FrameSettings, collect_frames


@pytest.fixture(scope="module")
def scenes():
    return [render_stereo_pair(64, 96, seed=s, max_disp=16.0) for s in range(5)]


def test_sgbm_pseudo_labels_keep_the_confident_matches(scenes):
    s = scenes[0]
    matcher = SGBMPredictor(32)
    proxy, conf = matcher.proxies(s["left"], s["right"], min_confidence=0.5)
    raw = matcher(s["left"], s["right"])
    assert proxy.shape == conf.shape == s["disp"].shape and proxy.dtype == np.float32
    assert ((conf >= 0) & (conf <= 1)).all()
    kept = np.isfinite(proxy)
    assert (conf[kept] >= 0.5).all() and not np.isfinite(proxy[conf < 0.5]).any()
    assert 0.2 < kept.mean() <= np.isfinite(raw).mean()
    err = lambda d, m: np.abs(d - s["disp"])[m & s["valid"]]  # noqa: E731
    assert (err(proxy, kept) > 2).mean() <= (err(raw, np.isfinite(raw)) > 2).mean()
    assert np.allclose(proxy[kept], raw[kept])
    with pytest.raises(InputError, match="min_confidence"):
        matcher.proxies(s["left"], s["right"], min_confidence=2.0)


def test_frames_are_spread_over_the_source_with_a_share_held_back(tmp_path, scenes):
    frames = ArrayFrames([(s["left"], s["right"]) for s in scenes])
    m = collect_frames(frames, str(tmp_path), FrameSettings(max_frames=4, held_share=0.5, max_disp=32),
                       description="five pairs")
    assert (m["train"], m["held"]) == (["000000", "000002"], ["000001", "000003"])
    assert m["size"] == [64, 96] and m["source"] == "five pairs" and m["skipped"] == []
    stored = FrameSet(str(tmp_path), "held")
    sample = stored[0]
    assert sample["left"].shape == (64, 96, 3) and np.array_equal(sample["left"], scenes[1]["left"])  # index 1 of 5
    expected, _ = SGBMPredictor(32).proxies(scenes[1]["left"], scenes[1]["right"])
    assert np.array_equal(np.isfinite(sample["proxy"]), np.isfinite(expected))
    assert np.abs(sample["proxy"] - expected)[np.isfinite(expected)].max() <= 1 / 128 + 1e-6
    assert 0 < m["proxy_density"] < 1
    assert json.load(open(tmp_path / "frames.json"))["train"] == m["train"]


def test_a_folder_is_reused_for_the_same_source_refused_for_another_and_redone_when_incomplete(tmp_path, scenes):
    frames = ArrayFrames([(s["left"], s["right"]) for s in scenes[:3]])
    settings = FrameSettings(held_share=0.5, max_disp=32)
    collect_frames(frames, str(tmp_path), settings, description="three")
    stamp = os.stat(tmp_path / "000000_left.png").st_mtime_ns
    said = []
    collect_frames(frames, str(tmp_path), settings, description="three", say=said.append)
    assert said == [f"reusing the 2 + 1 frames in {tmp_path}"]
    assert os.stat(tmp_path / "000000_left.png").st_mtime_ns == stamp
    with pytest.raises(InputError, match="another source or other settings"):
        collect_frames(frames, str(tmp_path), FrameSettings(held_share=0.3, max_disp=32), description="three")
    os.unlink(tmp_path / "frames.json")  # as a run killed while collecting leaves it
    m = collect_frames(frames, str(tmp_path), settings, description="three")
    assert len(m["train"]) + len(m["held"]) == 3


def test_unreadable_pairs_are_skipped_with_a_line_and_too_few_are_refused(tmp_path, scenes):
    for i, s in enumerate(scenes[:2]):
        write_image(tmp_path / f"l{i}.png", s["left"])
        write_image(tmp_path / f"r{i}.png", s["right"])
    (tmp_path / "broken.png").write_bytes(b"not a png")
    files = PairFiles([("0", str(tmp_path / "l0.png"), str(tmp_path / "r0.png")),
                       ("x", str(tmp_path / "broken.png"), str(tmp_path / "r1.png")),
                       ("1", str(tmp_path / "l1.png"), str(tmp_path / "r1.png"))])
    said = []
    m = collect_frames(files, str(tmp_path / "f"), FrameSettings(max_disp=32), say=said.append)
    assert len(m["skipped"]) == 1 and "broken.png" in m["skipped"][0] and said[0].startswith("skipping ")
    with pytest.raises(InputError, match="1 readable pair; adaptation needs at least 2"):
        collect_frames(files.select([0, 1]), str(tmp_path / "g"), FrameSettings(max_disp=32))
    odd = ArrayFrames([(scenes[0]["left"], scenes[0]["right"]), (scenes[1]["left"][:32], scenes[1]["right"][:32]),
                       (scenes[2]["left"], scenes[2]["right"])])
    m = collect_frames(odd, str(tmp_path / "h"), FrameSettings(max_disp=32))
    assert len(m["skipped"]) == 1 and "one recording has one size" in m["skipped"][0]


def test_sources_narrow_to_the_frames_picked():
    class Recording:  # what monsterpp.io.video.StereoSource looks like to VideoFrames
        def __len__(self):
            return 6

        def __iter__(self):
            for i in range(6):
                yield np.full((4, 4, 3), i, np.uint8), np.full((4, 4, 3), i, np.uint8)

    picked = VideoFrames(Recording()).select([1, 4])
    assert len(picked) == 2 and [(f.index, int(f.left[0, 0, 0])) for f in picked] == [(1, 1), (4, 4)]
    arrays = ArrayFrames([(np.zeros((2, 2, 3), np.uint8),) * 2] * 5).select([0, 3])
    assert len(arrays) == 2


def test_a_live_source_is_refused(tmp_path):
    class Live(Source):
        live = True

    with pytest.raises(InputError, match="recorded source"):
        collect_frames(Live(), str(tmp_path))
    with pytest.raises(InputError, match="at least 2"):
        FrameSettings(max_frames=1).check()


def test_the_crop_keeps_views_and_labels_together():
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
    sample = {"left": left, "right": left[:, ::-1].copy(), "proxy": np.arange(2400, dtype=np.float32).reshape(40, 60)}
    out = FrameCrop((32, 48))(sample, np.random.default_rng(1))
    assert out["left"].shape == (32, 48, 3) and out["proxy"].shape == (32, 48)
    y0, x0 = divmod(int(out["proxy"][0, 0]), 60)
    assert np.array_equal(out["left"], left[y0:y0 + 32, x0:x0 + 48])
    small = FrameCrop((64, 48))(sample, np.random.default_rng(1))
    assert small["left"].shape == (40, 48, 3)  # smaller than the crop: the dimension stays whole
