"""The monocular priors' official files by name: the registry, where they come from (a Hugging Face model
repository, a Space, a plain release URL), verification, and their place (``mono_weights``, never
``weights``). Downloads go to a loopback stand-in (:class:`_support.fake_hub.FakeHub`)."""

from __future__ import annotations

import hashlib
import io
import json
import os

import pytest
import torch

import monsterpp
from _support.fake_hub import FakeHub
from monsterpp import cli
from monsterpp.core.config import tiny_config
from monsterpp.core.errors import WeightsError, WeightsIntegrityError
from monsterpp.mono.priors import DepthAnythingPrior
from monsterpp.testing import seeded_param
from monsterpp.weights import catalogue, http, hub

SPACE = "test-org/test-space"
SPACE_FILE = "checkpoints/prior_test.pth"


def _prior_file(seed: int = 5) -> bytes:
    """An official-layout Depth Anything V2 file (``pretrained.*``, ``depth_head.*``) for the ViT-T prior."""
    prior = DepthAnythingPrior("vitt", version=2)
    sd = {f"pretrained.{k}": v for k, v in prior.encoder.state_dict().items()}
    sd.update({f"depth_head.{k}": v for k, v in prior.depth_head.state_dict().items()})
    sd = {k: seeded_param(k, tuple(v.shape), seed) for k, v in sd.items()}
    buf = io.BytesIO()
    torch.save(sd, buf)
    return buf.getvalue()


CONTENT = _prior_file()


@pytest.fixture
def server(env, monkeypatch):
    hub_ = FakeHub()
    monkeypatch.setenv("HF_ENDPOINT", hub_.url)
    yield hub_
    hub_.close()


def _register(monkeypatch, entry: catalogue.Release) -> catalogue.Release:
    monkeypatch.setitem(catalogue.WEIGHTS, entry.name.lower(), entry)
    for alias in entry.aliases:
        monkeypatch.setitem(catalogue.WEIGHTS, alias.lower(), entry)
    return entry


def _space_entry(monkeypatch, **fields) -> catalogue.Release:
    return _register(monkeypatch, catalogue.Release(
        SPACE_FILE, tiny_config(), "test bytes", repo_id=SPACE, repo_type="space", kind="mono", prior="dav2_vitt",
        licence=catalogue.DEPTH_ANYTHING_V1_LICENCE, aliases=("test_prior",), **fields))


def _url_entry(monkeypatch, server: FakeHub, content: bytes = CONTENT, **fields) -> catalogue.Release:
    sha = server.add("release-assets", "prior_url.pt", content)
    return _register(monkeypatch, catalogue.Release(
        "prior_url.pt", tiny_config(), "test bytes", repo_id="", direct_url=f"{server.url}/cdn/{sha}", kind="mono",
        prior="dav2_vitt", licence=catalogue.MIDAS_LICENCE, aliases=("url_prior",), integrity=catalogue._TOFU,
        **fields))


# ------------------------------------------------------------------------------------ the registry
def test_registry_lists_the_official_prior_files():
    mono = {r.name: r for r in catalogue.WEIGHTS.values() if r.kind == "mono"}
    assert sorted(mono) == ["depth_anything_v2_vitb", "depth_anything_v2_vitl", "depth_anything_v2_vits",
                            "depth_anything_vitb14", "depth_anything_vitl14", "depth_anything_vits14",
                            "dpt_beit_large_512"]
    v1 = mono["depth_anything_vitl14"]
    assert v1.url() == "https://huggingface.co/spaces/LiheYoung/Depth-Anything/resolve/main/checkpoints/depth_anything_vitl14.pth"
    assert v1.prior == "dav1_vitl" and v1.aliases == ("dav1_vitl",) and v1.licence.spdx == "Apache-2.0"
    v2 = mono["depth_anything_v2_vitl"]
    assert v2.url() == ("https://huggingface.co/depth-anything/Depth-Anything-V2-Large/resolve/main/"
                        "depth_anything_v2_vitl.pth")
    assert v2.licence.spdx == "CC-BY-NC-4.0" and not v2.licence.commercial_use
    assert mono["depth_anything_v2_vits"].licence.spdx == "Apache-2.0"
    midas = mono["dpt_beit_large_512"]
    assert midas.url() == "https://github.com/isl-org/MiDaS/releases/download/v3_1/dpt_beit_large_512.pt"
    assert midas.licence.spdx == "MIT" and midas.sha256 is None and "first download" in midas.integrity
    for r in mono.values():  # every prior file names a registered prior
        assert r.prior in monsterpp.mono.PRIORS and r.describe_model().endswith(" prior")


def test_a_prior_file_is_no_model_and_a_model_no_prior_file():
    with pytest.raises(WeightsError, match=r"dav1_vitl is the official file of a monocular prior \(Depth Anything "
                                           r"V1 ViT-L prior\), not a MonSter\+\+ model: .*mono_weights='dav1_vitl'"):
        monsterpp.load_model("dav1_vitl")
    with pytest.raises(WeightsError, match=r"Mix_all_large is a MonSter\+\+ model \(MonSter\+\+ ViT-L, max_disp "
                                           r"416\), not a monocular prior's file: load it with load_model"):
        monsterpp.create_model("monsterpp_tiny", mono_weights="Mix_all_large")


def test_the_command_line_refuses_a_prior_file_as_weights(capsys, tmp_path):
    left = tmp_path / "l.png"
    left.write_bytes(b"")
    assert cli.main(["predict", "--weights", "midas_beit_large_512", "--left", str(left), "--right", str(left)]) == 2
    err = capsys.readouterr().err
    assert "midas_beit_large_512 is the official file of a monocular prior (MiDaS v3.1 BEiT-L/16 512 prior)" in err
    assert "Traceback" not in err


def test_weights_list_shows_models_then_prior_files(env, capsys):
    assert cli.main(["weights", "list"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    names = [ln.split()[0] for ln in lines[1:] if ln.strip() and not ln.startswith("sources")]
    kinds = [catalogue.find_weights(n).kind for n in names]
    assert kinds == sorted(kinds, key=lambda k: k != "stereo") and "mono" in kinds
    assert "https://huggingface.co/spaces/LiheYoung/Depth-Anything" in out
    assert "https://github.com/isl-org/MiDaS/releases/download/v3_1/dpt_beit_large_512.pt" in out


# ------------------------------------------------------------------------ a file in a Hugging Face Space
def test_a_space_file_downloads_into_the_hub_cache_and_initialises_the_prior(server, env, monkeypatch, caplog):
    server.add(f"spaces/{SPACE}", SPACE_FILE, CONTENT)
    _space_entry(monkeypatch, sha256=hashlib.sha256(CONTENT).hexdigest(), size=len(CONTENT))
    with caplog.at_level("WARNING", logger="monsterpp"):
        path = hub.resolve_weights("test_prior", kind="mono")
    assert path.read_bytes() == CONTENT
    assert f"spaces--{SPACE.replace('/', '--')}" in str(path)
    assert "Apache License 2.0 (Depth Anything V1)" in caplog.text
    gets = server.requests("GET")
    assert len(gets) == 1

    torch.manual_seed(0)
    model = monsterpp.create_model(tiny_config(), mono_weights="test_prior")  # the cache, no second download
    assert len(server.requests("GET")) == 1
    sd = torch.load(io.BytesIO(CONTENT), weights_only=True)
    assert torch.equal(model.mono.encoder.blocks[1].attn.qkv.weight, sd["pretrained.blocks.1.attn.qkv.weight"])
    # The feature head starts from the depth head (as the official MonSter++ constructor does).
    assert torch.equal(model.mono.feature_head.scratch.refinenet3.out_conv.weight,
                       sd["depth_head.scratch.refinenet3.out_conv.weight"])


def test_offline_space_file_not_cached(server, env, monkeypatch):
    _space_entry(monkeypatch)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(WeightsError, match="HF_HUB_OFFLINE is set") as e:
        hub.resolve_weights("test_prior", kind="mono")
    assert f"/spaces/{SPACE}/resolve/main/{SPACE_FILE}" in str(e.value)
    assert server.requests() == []


# ------------------------------------------------------------------------------- a plain release URL
def test_url_file_first_download_is_recorded_and_later_uses_are_checked(server, env, monkeypatch, caplog):
    entry = _url_entry(monkeypatch, server)
    with caplog.at_level("WARNING", logger="monsterpp"):
        path = hub.resolve_weights("url_prior", kind="mono")
    assert path == env / "hf" / "monsterpp" / "downloads" / "prior_url" / "prior_url.pt"
    assert path.read_bytes() == CONTENT and not path.with_name("prior_url.pt.part").exists()
    assert "MIT License (MiDaS)" in caplog.text
    record = json.loads(path.with_name("prior_url.pt.sha256.json").read_text())
    assert record["sha256"] == hashlib.sha256(CONTENT).hexdigest() and record["size"] == len(CONTENT)
    assert record["checked_against"] == "first download" and record["url"] == entry.url()

    caplog.clear()
    with caplog.at_level("WARNING", logger="monsterpp"):
        assert hub.resolve_weights("url_prior", kind="mono") == path
    assert len(server.requests("GET")) == 1 and caplog.text == ""  # no network, licence shown once
    with open(path, "r+b") as f:  # damaged later, same size
        f.seek(100)
        f.write(b"\xff\xff\xff\xff")
    with pytest.raises(WeightsIntegrityError, match="failed verification against its first download's values "
                                                    r"\(sha256 mismatch.*was removed"):
        hub.resolve_weights("url_prior", kind="mono")
    assert not path.exists()


def test_url_file_interrupted_transfer_resumes(server, env, monkeypatch):
    _url_entry(monkeypatch, server)
    server.drop_gets = 1
    path = hub.resolve_weights("url_prior", kind="mono")
    assert path.read_bytes() == CONTENT
    gets = server.requests("GET")
    assert len(gets) == 2 and gets[0][2] is None and gets[1][2].startswith("bytes=")
    assert int(gets[1][2][len("bytes="):-1]) > 0


def test_url_file_that_keeps_failing_leaves_nothing(server, env, monkeypatch):
    entry = _url_entry(monkeypatch, server)
    server.drop_gets = 1000
    with pytest.raises(WeightsError, match=r"could not download .*/cdn/.*nothing was kept, run the same command again"):
        hub.resolve_weights("url_prior", kind="mono")
    assert len(server.requests("GET")) == http.ATTEMPTS
    folder = http.download_dir(entry)
    assert not folder.exists() or os.listdir(folder) == []


def test_url_file_against_a_registry_hash(server, env, monkeypatch):
    _url_entry(monkeypatch, server, sha256="ab" * 32)
    with pytest.raises(WeightsIntegrityError, match="against the registry's values .*sha256 mismatch"):
        hub.resolve_weights("url_prior", kind="mono")


def test_url_file_offline(server, env, monkeypatch):
    _url_entry(monkeypatch, server)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(WeightsError, match=r"prior_url is not downloaded .*HF_HUB_OFFLINE is set.*by hand"):
        hub.resolve_weights("url_prior", kind="mono")
    monkeypatch.delenv("HF_HUB_OFFLINE")
    path = hub.resolve_weights("url_prior", kind="mono")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert hub.resolve_weights("url_prior", kind="mono") == path  # downloaded once: fine offline
    assert cli.main(["weights", "path", "url_prior"]) == 0
