"""The models' stages (monsterpp.models.base, monster, mvs, rt): begin -> step x N -> finish is forward, step
kinds follow the schedules, steps beyond the schedule run, and a misuse of the stages says what is wrong."""

import numpy as np
import pytest
import torch

import monsterpp
from monsterpp.core.config import monster_config, rt_config, tiny_config
from monsterpp.data.multiview import render_mvs_sample
from monsterpp.models.checkpoints import load_state_dict_into
from monsterpp.models.factory import build_model

from _support.parity import official_state_dict


def _pair(h=64, w=128, seed=0):
    g = torch.Generator().manual_seed(seed)
    left = torch.rand(1, 3, h, w, generator=g) * 255
    return left, torch.roll(left, shifts=-6, dims=-1) + torch.rand(1, 3, h, w, generator=g) * 5


def _staged(model, *inputs, iters, kinds=None, **kw):
    st = model.begin(*inputs, **kw)
    for kind in kinds or model.step_kinds(iters):
        model.step(st, kind)
    return st, model.finish(st)


def _equal(a, b):
    if isinstance(a, (tuple, list)):
        assert len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
        return True
    if hasattr(a, "__dataclass_fields__"):
        for name in a.__dataclass_fields__:
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None) == (y is None), name
            if x is not None:
                _equal(x, y)
        return True
    assert torch.equal(a, b)
    return True


@pytest.fixture(scope="module")
def stereo():
    torch.manual_seed(0)
    return monsterpp.create_model("monsterpp_tiny").eval()


@pytest.fixture(scope="module")
def rt():
    m = build_model(rt_config("vits"))
    load_state_dict_into(m, official_state_dict("rt_vits", 8))
    return m.eval()


def test_step_kinds_follow_the_schedules(stereo, rt):
    with torch.device("meta"):  # the kinds need a config, no weights
        vits = build_model(monster_config("vits"))
        conv = build_model(tiny_config(fusion="conv", mono_update="none"))
        mvs = monsterpp.create_model("monsterpp_mvs_tiny")
    assert vits.step_kinds(9) == ("stereo",) * 2 + ("align",) + ("mutual",) * 6
    assert vits.step_kinds(7) == ("align",) + ("mutual",) * 6
    assert vits.step_kinds(3) == ("mutual",) * 3           # official: no alignment under 7 steps
    assert stereo.step_kinds(6) == ("stereo",) * 2 + ("align",) + ("mutual",) * 3   # mutual_iters 4
    assert mvs.step_kinds(2) == ("align", "mutual")          # MVS aligns whatever the count
    assert conv.step_kinds(4) == ("stereo",) * 4
    assert rt.step_kinds(4) == ("s16", "s8", "s4", "mutual")
    assert rt.step_kinds(8, test_mode=False) == ("s16",) * 2 + ("s8",) * 2 + ("s4",) * 3 + ("mutual",)


@pytest.mark.parametrize("test_mode", [True, False])
def test_stereo_stages_are_forward(stereo, test_mode):
    left, right = _pair()
    with torch.inference_mode():
        want = stereo(left, right, iters=6, test_mode=test_mode)
        st, got = _staged(stereo, left, right, iters=6, test_mode=test_mode)
    _equal(got, want)
    assert st.steps == 6 and st.depth_mono.shape == (1, 1, 64, 128)   # the prior's map stays for the caller
    with torch.inference_mode():
        want = stereo(left, right, iters=6, return_confidence=True, init_disp=torch.full_like(left[:, :1], 3.0))
        _, got = _staged(stereo, left, right, iters=6, return_confidence=True,
                         init_disp=torch.full_like(left[:, :1], 3.0))
    _equal(got, want)


@pytest.mark.parametrize("test_mode", [True, False])
def test_rt_stages_are_forward(rt, test_mode):
    left, right = _pair(seed=3)
    iters = 4 if test_mode else 8
    with torch.inference_mode():
        want = rt(left, right, iters=iters, test_mode=test_mode)
        st = rt.begin(left, right, test_mode=test_mode)
        for kind in rt.step_kinds(iters, test_mode):
            rt.step(st, kind)
        got = rt.finish(st)
    _equal(got, want)
    assert st.stage == 2 and st.steps == len(rt.step_kinds(iters, test_mode))


def test_mvs_stages_are_forward():
    torch.manual_seed(0)
    model = monsterpp.create_model("monsterpp_mvs_tiny").eval()
    s = render_mvs_sample(64, 64, seed=4, n_views=3)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None]  # noqa: E731
    views = (t(s["images"]).permute(0, 1, 4, 2, 3).float(), t(s["intrinsics"]), t(s["poses"]), t(s["depth_range"]))
    with torch.inference_mode():
        for kw in ({}, {"return_confidence": True}, {"test_mode": False}):
            want = model(*views, iters=3, **kw)
            _, got = _staged(model, *views, iters=3, **kw)
            _equal(got, want)


def test_steps_beyond_the_schedule_keep_refining(stereo):
    """A caller may run more stereo steps before the mutual ones than the schedule would (the anytime
    modes do): each step's update is there to read, and the result stays a disparity of the pair."""
    left, right = _pair(seed=5)
    with torch.inference_mode():
        st = stereo.begin(left, right)
        updates = []
        for kind in ("stereo",) * 8 + ("align",) + ("mutual",) * 3:
            stereo.step(st, kind)
            updates.append(st.delta.abs().mean().item())
        disp = stereo.finish(st)
        six = stereo(left, right, iters=6)
    assert disp.shape == (1, 1, 64, 128) and torch.isfinite(disp).all()
    assert not torch.equal(disp, six) and (disp - six).abs().mean() < 0.5 * six.abs().mean()
    assert all(u > 0 for u in updates)


def test_misused_stages_say_what_is_wrong(stereo, rt):
    left, right = _pair()
    with torch.inference_mode():
        st = stereo.begin(left, right)
        with pytest.raises(ValueError, match="at least one step before finish"):
            stereo.finish(st)
        with pytest.raises(ValueError, match="unknown refinement step kind 'gru'; known: stereo, align, mutual"):
            stereo.step(st, "gru")
        stereo.step(st, "stereo")
        with pytest.raises(ValueError, match="ended on a stereo step; the final refinement needs a mutual step"):
            stereo.finish(st)
        r = rt.begin(left, right)
        with pytest.raises(ValueError, match="a 's8' step cannot follow stage 0 after 0 steps"):
            rt.step(r, "s8")
        rt.step(r, "s16")
        with pytest.raises(ValueError, match="finishes after its mutual step"):
            rt.finish(r)
        with pytest.raises(ValueError, match="unknown RT-MonSter\\+\\+ step kind 'x'"):
            rt.step(r, "x")
