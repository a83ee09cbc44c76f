"""Row-strip tiling (monsterpp.inference.tiling, predict(max_memory=..., strip_rows=...)) and the heap setting
a memory budget applies (monsterpp.inference.hostmem)."""

import numpy as np
import pytest
import torch
import torch.nn as nn

import monsterpp
from monsterpp.core.errors import InputError
from monsterpp.inference.oneshot import predict
from monsterpp.inference.tiling import (MIN_STRIP_ROWS, blend_weights, parse_memory, plan_strips, predict_in_strips,
                                       strip_rows_for_budget)
from monsterpp.models.memory import estimate_bytes


@pytest.mark.parametrize("height,rows,overlap", [(256, 128, 64), (800, 256, 64), (800, 192, 32), (96, 64, 0),
                                                 (1024, 320, 64)])
def test_strips_cover_the_image_with_the_overlap_asked_for(height, rows, overlap):
    strips = plan_strips(height, rows, overlap)
    assert strips[0][0] == 0 and strips[-1][1] == height
    assert all(e - s == rows for s, e in strips)
    for (s0, e0), (s1, e1) in zip(strips, strips[1:]):
        assert s1 > s0 and e0 - s1 >= overlap  # neighbours share at least `overlap` rows, no gap
    # as few strips as that allows
    assert len(strips) == max(2, -(-(height - overlap) // (rows - overlap)))


def test_one_strip_when_it_is_tall_enough_and_bad_plans_are_named():
    assert plan_strips(256, 256, 64) == [(0, 256)]
    assert plan_strips(256, 512, 64) == [(0, 256)]
    with pytest.raises(InputError, match="overlap .* smaller than the strip"):
        plan_strips(512, 128, 128)
    with pytest.raises(InputError, match="positive"):
        plan_strips(512, 0, 0)


@pytest.mark.parametrize("height,rows,overlap", [(256, 128, 64), (800, 256, 96), (640, 192, 160)])
def test_blend_weights_sum_to_one_on_every_row_and_ramp_across_seams(height, rows, overlap):
    strips = plan_strips(height, rows, overlap)
    weights = blend_weights(strips, height)
    total = np.zeros(height)
    for (s, e), w in zip(strips, weights):
        assert w.shape == (e - s,) and w.dtype == np.float32 and bool((w > 0).all())
        total[s:e] += w
    np.testing.assert_allclose(total, np.ones(height), atol=1e-6)
    # the first strip alone owns its top rows, and hands over gradually
    s1 = strips[1][0]
    assert float(weights[0][0]) == 1.0 and bool((np.diff(weights[0][s1:]) <= 1e-7).all())


class RowLocal(nn.Module):
    """A 'stereo model' whose output at a pixel depends only on that pixel: tiled == untiled exactly."""

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, **kw):
        return (left[:, :1] - 0.5 * right[:, 1:2]) / 7.0


def test_strips_are_placed_and_blended_where_they_belong():
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (300, 200, 3), dtype=np.uint8)  # padded to 320 rows, odd sizes on purpose
    right = rng.integers(0, 256, (300, 200, 3), dtype=np.uint8)
    whole = predict(RowLocal(), left, right)
    for rows in (64, 96, 128, 256):
        tiled = predict(RowLocal(), left, right, strip_rows=rows)
        np.testing.assert_allclose(tiled, whole, atol=1e-4)
    assert whole.shape == (300, 200)


def test_a_run_in_strips_says_so(caplog):
    img = np.zeros((256, 128, 3), np.uint8)
    with caplog.at_level("INFO", logger="monsterpp"):
        predict(RowLocal(), img, img, strip_rows=128)
    assert "running 256x128 as 3 row strips of 128 rows (neighbours share at least 64)" in caplog.text
    caplog.clear()
    with caplog.at_level("INFO", logger="monsterpp"):
        predict(RowLocal(), img, img)
    assert "strips" not in caplog.text


@pytest.fixture(scope="module")
def default_model():
    from monsterpp.weights.hub import resolve_weights

    return monsterpp.load_model(resolve_weights("monsterpp_tiny"))


@pytest.fixture(scope="module")
def sample():
    from monsterpp.app.demo import sample_dir
    from monsterpp.io.formats import read_image, read_pfm

    d = sample_dir()
    return read_image(d / "left.png"), read_image(d / "right.png"), read_pfm(d / "disp_gt.pfm")


@pytest.fixture(scope="module")
def run(default_model, sample):
    """The default model on the sample pair, each distinct set of predict() arguments computed once."""
    cache = {}

    def go(**kw):
        key = tuple(sorted(kw.items()))
        if key not in cache:
            cache[key] = predict(default_model, sample[0], sample[1], **kw)
        return cache[key]

    return go


def test_default_model_in_strips_stays_close_to_one_pass(run, sample):
    """The sample pair (256 x 512) in two 192-row strips sharing 128 rows, vs one pass: the bound the
    README states (mean |difference| < 0.5 px, EPE within 0.1 px)."""
    gt = sample[2]
    whole = run()
    tiled = run(strip_rows=192)
    diff = np.abs(tiled - whole)
    valid = np.isfinite(gt) & (gt > 0)
    epe_whole, epe_tiled = (float(np.abs(d - gt)[valid].mean()) for d in (whole, tiled))
    assert 0.0 < diff.mean() < 0.5, diff.mean()
    assert abs(epe_tiled - epe_whole) < 0.1, (epe_whole, epe_tiled)


def test_memory_budget_picks_the_tallest_strip_that_fits(default_model):
    from monsterpp.models.memory import FIXED_BYTES

    h, w = 800, 2560
    full = estimate_bytes(default_model, h, w)
    fixed = FIXED_BYTES + sum(t.numel() * t.element_size() for t in default_model.state_dict().values())
    # fixed part + a part linear in the pixels
    assert full > fixed and estimate_bytes(default_model, 2 * h, w) - fixed == pytest.approx(2 * (full - fixed), rel=1e-6)
    assert strip_rows_for_budget(default_model, h, w, full) is None  # fits: one pass
    budget = (full + fixed) // 2
    rows = strip_rows_for_budget(default_model, h, w, budget)
    assert rows % 32 == 0 and MIN_STRIP_ROWS <= rows < h
    assert estimate_bytes(default_model, rows, w) <= budget < estimate_bytes(default_model, rows + 32, w)
    with pytest.raises(InputError, match=r"x2560 pair \(padded\) does not fit `max_memory` .*: one pass needs about "):
        strip_rows_for_budget(default_model, h, w, fixed + 1000)


def test_max_memory_runs_in_strips_and_a_generous_one_changes_nothing(default_model, run, sample):
    np.testing.assert_array_equal(run(max_memory="100G"), run())
    tight = estimate_bytes(default_model, 192, 512)  # room for a 192-row strip, not the 256-row image
    assert strip_rows_for_budget(default_model, 256, 512, tight) == 192
    np.testing.assert_array_equal(run(max_memory=tight), run(strip_rows=192))
    with pytest.raises(InputError, match="does not fit `max_memory`"):
        predict(default_model, sample[0], sample[1], max_memory="1M")


@pytest.mark.parametrize("text,value", [("8G", 8 * 2 ** 30), ("8GiB", 8 * 2 ** 30), ("512M", 512 * 2 ** 20),
                                        ("1.5g", int(1.5 * 2 ** 30)), ("6", 6 * 2 ** 30), ("64kb", 64 * 2 ** 10)])
def test_parse_memory(text, value):
    assert parse_memory(text) == value


@pytest.mark.parametrize("text", ["lots", "-1G", "0", "nanG", ""])
def test_parse_memory_refuses_what_is_not_a_size(text):
    with pytest.raises(InputError, match="memory"):
        parse_memory(text)


@pytest.mark.parametrize("kw,match", [({"strip_rows": 100}, "multiple of 32"), ({"strip_rows": 32}, "at least 64"),
                                      ({"strip_rows": 128, "strip_overlap": 128}, "smaller than strip_rows"),
                                      ({"strip_overlap": -1}, "non-negative"), ({"max_memory": "big"}, "memory size")])
def test_bad_tiling_arguments_are_named(kw, match):
    img = np.zeros((256, 128, 3), np.uint8)
    with pytest.raises(InputError, match=match):
        predict(RowLocal(), img, img, **kw)


def test_cli_reads_the_budget_and_refuses_a_bad_one(tmp_path, capsys):
    from monsterpp.cli import main

    with pytest.raises(SystemExit) as e:
        main(["predict", "--left", "l.png", "--right", "r.png", "--max-memory", "plenty"])
    assert e.value.code == 2
    assert "cannot read a memory size from 'plenty'" in capsys.readouterr().err


def test_heap_retention_setting_is_applied_once_where_glibc_has_it():
    import sys

    from monsterpp.inference import hostmem

    first = hostmem.limit_heap_retention()
    assert hostmem.limit_heap_retention() is first
    if sys.platform.startswith("linux"):
        import platform

        assert first is (platform.libc_ver()[0] == "glibc")


def test_strips_of_numpy_arrays_blend_as_tensors_do():
    """A graph runtime's strips are numpy: the same strips, weights and sums as on tensors."""
    g = torch.Generator().manual_seed(6)
    left, right = torch.rand(1, 3, 320, 64, generator=g), torch.rand(1, 3, 320, 64, generator=g)

    def run(l, r, init):
        if isinstance(l, np.ndarray):
            return (l[:, :1] * 3.0 - r[:, 1:2]).copy(), (l[:, 2:] * 0.5).copy()
        return l[:, :1] * 3.0 - r[:, 1:2], l[:, 2:] * 0.5

    want = predict_in_strips(run, left, right, 128, 64)
    got = predict_in_strips(run, left.numpy(), right.numpy(), 128, 64)
    for w, o in zip(want, got):
        assert isinstance(o, np.ndarray) and o.dtype == np.float32
        np.testing.assert_array_equal(o, w.numpy())
