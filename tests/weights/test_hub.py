"""Weights by name: the registry, and the real download code against a loopback stand-in for the hub.

Nothing here reaches the internet: every test runs with ``HF_ENDPOINT`` pointing at a
:class:`_fake_hub.FakeHub` on 127.0.0.1 (or at nothing), a temporary ``HF_HOME``, and a socket guard that
fails any connection to an address other than the loopback one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import socket

import pytest
import torch

import monsterpp
from _support.fake_hub import FakeHub
from monsterpp import cli
from monsterpp.core.config import rt_config
from monsterpp.core.errors import WeightsError, WeightsIntegrityError, WeightsNotFoundError
from monsterpp.weights import catalogue, hub

REPO = "test-org/test-weights"
FILE = "Tiny_test.pth"
CONTENT = bytes(range(256)) * 4096  # 1 MiB: several read chunks, so a dropped transfer is really mid-body


@pytest.fixture
def fake_hub(env, monkeypatch):
    """A running loopback hub serving CONTENT as REPO/FILE, registered as ``Tiny_test`` (sha256 known)."""
    server = FakeHub()
    sha = server.add(REPO, FILE, CONTENT)
    monkeypatch.setenv("HF_ENDPOINT", server.url)
    register(monkeypatch, sha256=sha, size=len(CONTENT))
    yield server
    server.close()


def register(monkeypatch, **fields) -> catalogue.Release:
    """A stand-in registry entry for REPO/FILE (whatever ``fields`` say about sha256 and size)."""
    entry = catalogue.Release(FILE, rt_config("vits"), "test bytes", repo_id=REPO, revision="main",
                              **{"sha256": None, "size": None, **fields})
    monkeypatch.setitem(catalogue.WEIGHTS, entry.name.lower(), entry)
    return entry


def blobs(env) -> list:
    folder = env / "hf" / "hub" / f"models--{REPO.replace('/', '--')}" / "blobs"
    return sorted(os.listdir(folder)) if folder.is_dir() else []


# ------------------------------------------------------------------------------------ the registry
def test_registry_records_every_release_with_source_licence_and_integrity():
    official = [r for r in catalogue.WEIGHTS.values() if not r.embedded and r.kind == "stereo"]
    assert sorted(r.filename for r in official) == sorted(catalogue.RELEASES)
    assert len(official) == 7
    for r in official:
        assert r.repo_id == "cjd24/MonSter-plusplus" and r.revision == "main"
        assert r.url() == f"https://huggingface.co/cjd24/MonSter-plusplus/resolve/main/{r.filename}"
        assert r.licence.commercial_use is False and "non-commercial" in r.licence.summary
        assert r.licence.url == "https://github.com/Junda24/MonSter-plusplus/blob/main/LICENSE"
        if r.sha256 is None:  # unknown values are said to be unknown, and how they are checked instead
            assert "not known" in r.integrity and "hub" in r.integrity
        else:
            assert re.fullmatch(r"[0-9a-f]{64}", r.sha256) and "Hugging Face page" in r.integrity
    assert {r.name for r in official if r.sha256} == {"Mix_all_large", "ETH3D_large"}
    default = catalogue.find_weights("default")
    assert default is catalogue.DEFAULT_WEIGHTS and default.embedded and default.name == "monsterpp_tiny"
    assert default.licence.spdx == "Apache-2.0" and default.config == catalogue.model_config("monsterpp_tiny")


@pytest.mark.parametrize("spec,name", [("Mix_all_large", "Mix_all_large"), ("mix_all_large.pth", "Mix_all_large"),
                                       ("KITTI_2015", "KITTI_2015"), ("kitti_2015.PTH", "KITTI_2015"),
                                       ("DEFAULT", "monsterpp_tiny"), ("monsterpp_tiny.safetensors", "monsterpp_tiny")])
def test_names_are_case_insensitive_with_or_without_extension(spec, name):
    assert catalogue.find_weights(spec).name == name


def test_unknown_name_and_missing_path_say_what_exists(env):
    with pytest.raises(WeightsNotFoundError, match="no registered weights are called 'Mix_all'") as e:
        hub.resolve_weights("Mix_all")
    assert "Mix_all_large" in str(e.value) and "default" in str(e.value)
    assert isinstance(e.value, FileNotFoundError)
    with pytest.raises(FileNotFoundError, match=r"checkpoint not found: .*/Mix_all_large.pth \(no such file\)"):
        hub.resolve_weights(env / "Mix_all_large.pth")  # a path is a path, never a download


def test_an_existing_file_wins_over_a_name(env, monkeypatch):
    monkeypatch.chdir(env)
    (env / "Mix_all_large.pth").write_bytes(b"local")
    assert hub.resolve_weights("Mix_all_large.pth") == hub.Path("Mix_all_large.pth")


# --------------------------------------------------------------------------- download and the cache
def test_first_download_then_cache_reuse_and_licence_once(fake_hub, env, caplog):
    with caplog.at_level("WARNING", logger="monsterpp"):
        path = hub.resolve_weights("tiny_test")  # case-insensitive, without .pth
    assert path.read_bytes() == CONTENT
    assert str(path).startswith(str(env / "hf" / "hub")) and path.name == FILE
    assert [m for m, _, _ in fake_hub.requests()] == ["HEAD", "GET"]
    err = caplog.text  # the licence is a warning of the monsterpp logger
    assert "Tiny_test" in err and "MonSter-plusplus Model License v1.0 (NON-COMMERCIAL)" in err
    assert catalogue.OFFICIAL_LICENCE.url in err

    caplog.clear()
    with caplog.at_level("WARNING", logger="monsterpp"):
        again = hub.resolve_weights("Tiny_test.pth")
    assert again == path
    assert len(fake_hub.requests()) == 2  # no second GET, not even a HEAD
    assert caplog.text == ""  # the licence is shown once per file
    assert (env / "hf" / "monsterpp" / "licence-shown" / "Tiny_test").is_file()


def test_hf_hub_cache_is_respected(fake_hub, env, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(env / "elsewhere"))
    path = hub.resolve_weights("Tiny_test")
    assert str(path).startswith(str(env / "elsewhere" / f"models--{REPO.replace('/', '--')}" / "snapshots"))


def test_offline_with_the_file_cached(fake_hub, env, monkeypatch):
    path = hub.resolve_weights("Tiny_test")
    fake_hub.close()  # the hub is gone, and offline mode forbids trying anyway
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert hub.resolve_weights("Tiny_test") == path
    assert hub.download(catalogue.WEIGHTS["tiny_test"]) == path  # monsterpp weights download, offline, cached


def test_offline_without_cache_says_what_to_do(fake_hub, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(WeightsError) as e:
        hub.resolve_weights("Tiny_test")
    msg = str(e.value)
    assert "HF_HUB_OFFLINE is set" in msg and "not in the Hugging Face cache" in msg
    assert f"{fake_hub.url}/{REPO}/resolve/main/{FILE}" in msg and "`weights` PATH" in msg
    assert fake_hub.requests() == []


def test_unreachable_hub_without_cache_says_what_to_do(env, monkeypatch):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("HF_ENDPOINT", f"http://127.0.0.1:{port}")
    register(monkeypatch)
    with pytest.raises(WeightsError, match=r"could not download test-org/test-weights/Tiny_test.pth from "
                                           r"http://127.0.0.1:\d+ .*check the connection and run again.*`weights` PATH"):
        hub.resolve_weights("Tiny_test")


def test_missing_file_on_the_hub(fake_hub, monkeypatch):
    entry = dataclasses.replace(catalogue.WEIGHTS["tiny_test"], filename="Not_there.pth")
    monkeypatch.setitem(catalogue.WEIGHTS, "not_there", entry)
    with pytest.raises(WeightsError, match="cannot download test-org/test-weights/Not_there.pth .*answered 404"):
        hub.resolve_weights("Not_there")


def test_interrupted_download_resumes_and_ends_verified(fake_hub, env):
    fake_hub.drop_gets = 1  # the first transfer breaks off half-way
    path = hub.resolve_weights("Tiny_test")
    assert path.read_bytes() == CONTENT
    gets = fake_hub.requests("GET")
    assert len(gets) == 2 and gets[0][2] is None
    assert gets[1][2] is not None and gets[1][2].startswith("bytes=")  # resumed where it stopped
    assert int(gets[1][2][len("bytes="):-1]) > 0


def test_download_that_keeps_failing_leaves_nothing_then_succeeds(fake_hub, env):
    fake_hub.drop_gets = 1000
    with pytest.raises(WeightsError, match="download of test-org/test-weights/Tiny_test.pth .* was interrupted.*"
                                           "run the same command again"):
        hub.resolve_weights("Tiny_test")
    assert blobs(env) == []  # no partial file left behind
    assert hub.cached_path(catalogue.WEIGHTS["tiny_test"]) is None
    fake_hub.drop_gets = 0
    assert hub.resolve_weights("Tiny_test").read_bytes() == CONTENT


def test_corrupted_download_is_named_and_removed(fake_hub, env):
    sha = hashlib.sha256(CONTENT).hexdigest()
    bad = bytearray(CONTENT)
    bad[1000] ^= 0xFF  # same size, one byte wrong
    fake_hub.serve_instead[sha] = bytes(bad)
    with pytest.raises(WeightsIntegrityError) as e:
        hub.resolve_weights("Tiny_test")
    msg = str(e.value)
    assert f"sha256 mismatch: {hashlib.sha256(bad).hexdigest()} instead of {sha}" in msg
    assert "the registry's values" in msg and "removed from the Hugging Face cache" in msg
    assert blobs(env) == [] and hub.cached_path(catalogue.WEIGHTS["tiny_test"]) is None
    del fake_hub.serve_instead[sha]  # the hub is healthy again: the next try downloads afresh
    assert hub.resolve_weights("Tiny_test").read_bytes() == CONTENT


def test_without_a_registry_hash_the_hub_reported_sha256_is_checked(fake_hub, env, monkeypatch):
    register(monkeypatch)  # sha256 and size unknown to the registry
    sha = hashlib.sha256(CONTENT).hexdigest()
    fake_hub.serve_instead[sha] = CONTENT[::-1]
    with pytest.raises(WeightsIntegrityError, match="against the hub-reported values .*sha256 mismatch"):
        hub.resolve_weights("Tiny_test")
    assert blobs(env) == []
    del fake_hub.serve_instead[sha]
    path = hub.resolve_weights("Tiny_test")
    record = hub._read_record(path)  # what was observed is recorded
    assert record["hub_sha256"] == sha == record["sha256"] and record["hub_size"] == len(CONTENT)
    assert record["checked_against"] == "hub-reported"


def test_a_cached_file_damaged_later_is_detected_and_removed(fake_hub, env):
    path = hub.resolve_weights("Tiny_test")
    blob = os.path.realpath(path)
    os.chmod(blob, 0o644)
    with open(blob, "r+b") as f:  # same size, so only the hash can tell
        f.seek(10)
        f.write(b"\x00\x00\x00\x00")
    with pytest.raises(WeightsIntegrityError, match="sha256 mismatch.*removed from the Hugging Face cache"):
        hub.resolve_weights("Tiny_test")
    assert not os.path.exists(blob) and not os.path.lexists(path)
    assert len(fake_hub.requests("GET")) == 1  # detected from the cache, no network needed
    assert hub.resolve_weights("Tiny_test").read_bytes() == CONTENT  # and fetched again


def test_recorded_size_is_checked(fake_hub, env, monkeypatch):
    register(monkeypatch, size=len(CONTENT) + 1)
    with pytest.raises(WeightsIntegrityError, match=rf"it has {len(CONTENT)} bytes instead of {len(CONTENT) + 1}"):
        hub.resolve_weights("Tiny_test")


def test_hub_serving_another_file_than_recorded(fake_hub, env, monkeypatch):
    register(monkeypatch, sha256="ab" * 32)
    with pytest.raises(WeightsIntegrityError, match="no longer the recorded file .*removed from the cache"):
        hub.resolve_weights("Tiny_test")
    assert blobs(env) == []


# ------------------------------------------------------------------- the embedded default and models
@pytest.fixture(scope="module")
def tiny_fp16(tmp_path_factory):
    """A random-weight monsterpp_tiny saved in float16, as the shipped default is; with its float32 model."""
    torch.manual_seed(0)
    model = monsterpp.create_model("monsterpp_tiny")
    path = monsterpp.save_model(model, tmp_path_factory.mktemp("tiny") / "monsterpp_tiny.safetensors",
                                dtype=torch.float16)
    return path, model


def test_default_resolves_to_the_embedded_file_without_network(env, monkeypatch, tiny_fp16, caplog):
    path, original = tiny_fp16
    monkeypatch.setenv(hub.DEFAULT_WEIGHTS_ENV, str(path))
    monkeypatch.setenv("HF_ENDPOINT", "http://192.0.2.1")  # would fail the socket guard if contacted
    with caplog.at_level("WARNING", logger="monsterpp"):
        assert hub.resolve_weights("default") == path
    assert "Apache License 2.0" in caplog.text
    model = monsterpp.load_model("default")  # the one entry point takes names
    assert model.config == original.config
    loaded, saved = model.state_dict(), original.state_dict()
    for k, v in loaded.items():
        if v.is_floating_point():
            assert v.dtype == torch.float32, k  # float16 on disk, float32 in the model
            assert torch.equal(v, saved[k].to(torch.float16).float()), k


def test_missing_default_file_names_it(env, monkeypatch):
    monkeypatch.setenv(hub.DEFAULT_WEIGHTS_ENV, str(env / "gone.safetensors"))
    with pytest.raises(WeightsError, match=rf"the default weights file is missing: {re.escape(str(env))}/gone"):
        hub.resolve_weights("default")


def test_git_lfs_pointer_instead_of_the_default(env, monkeypatch):
    pointer = env / "monsterpp_tiny.safetensors"
    pointer.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 123\n")
    monkeypatch.setenv(hub.DEFAULT_WEIGHTS_ENV, str(pointer))
    with pytest.raises(WeightsError, match="is a Git LFS pointer, not the weights; .*git lfs pull"):
        hub.resolve_weights("default")


def test_shipped_default_matches_the_registry():
    """Once the trained default is committed: it fits the budget, the registry's size/sha256 and the config."""
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv(hub.DEFAULT_WEIGHTS_ENV, raising=False)
        path = hub.embedded_path()
    if not path.is_file():
        pytest.skip(f"{path} is not committed yet")
    entry = catalogue.DEFAULT_WEIGHTS
    assert path.stat().st_size <= 25 * 2**20
    assert entry.size == path.stat().st_size and entry.sha256 == hub.file_sha256(path)
    model = monsterpp.load_model(path)
    assert model.config.encoder == "vitt" and all(p.dtype == torch.float32 for p in model.parameters())


def test_load_model_downloads_a_registered_checkpoint(fake_hub, env, monkeypatch, tiny_fp16):
    path, original = tiny_fp16
    data = path.read_bytes()
    sha = fake_hub.add(REPO, "tiny_model.safetensors", data)
    entry = catalogue.Release("tiny_model.safetensors", original.config, "random", repo_id=REPO, sha256=sha)
    monkeypatch.setitem(catalogue.WEIGHTS, "tiny_model", entry)
    from monsterpp.methods import load_method  # monsterpp evaluate --weights NAME -> load_model(NAME)

    predictor = load_method("model", {"weights": "Tiny_Model", "device": "cpu"})
    assert predictor.model.config == original.config and not predictor.model.training
    assert len(fake_hub.requests("GET")) == 1
    assert monsterpp.weights.resolve_weights("tiny_model.safetensors").read_bytes() == data
    assert len(fake_hub.requests("GET")) == 1  # from the cache


# ------------------------------------------------------------------------------------ command line
def run_cli(capsys, *argv, load=None):
    rc = cli.main([str(a) for a in argv], load_model=load)
    out, err = capsys.readouterr()
    return rc, out, err


def test_weights_list_download_and_path(fake_hub, env, capsys):
    rc, out, _ = run_cli(capsys, "weights", "list")
    assert rc == 0
    rows = {line.split()[0]: line for line in out.splitlines() if line and not line.startswith(("NAME", "hub"))}
    assert set(rows) >= {"monsterpp_tiny", "Mix_all_large", "Zero_shot", "Tiny_test"}
    assert "1.56 GB" in rows["Mix_all_large"] and "(non-commercial)" in rows["Mix_all_large"]
    assert "RT-MonSter++ ViT-S, max_disp 416" in rows["Zero_shot"]
    assert "(default)" in rows["monsterpp_tiny"] and "Apache-2.0" in rows["monsterpp_tiny"]
    assert rows["Tiny_test"].endswith("not downloaded") and "1.0 MB" in rows["Tiny_test"]
    assert str(env / "hf" / "hub") in out
    assert fake_hub.requests() == []  # listing never touches the network

    rc, _, err = run_cli(capsys, "weights", "path", "Tiny_test")
    assert rc == 2 and err.strip() == (
        f"monsterpp: error: Tiny_test is not downloaded yet (not in the Hugging Face cache {env / 'hf' / 'hub'}); "
        "run: monsterpp weights download Tiny_test")

    rc, out, _ = run_cli(capsys, "weights", "download", "tiny_test")
    assert rc == 0 and open(out.strip(), "rb").read() == CONTENT
    rc, out2, _ = run_cli(capsys, "weights", "path", "TINY_TEST")
    assert rc == 0 and out2 == out
    rc, out, _ = run_cli(capsys, "weights", "list")
    assert [line for line in out.splitlines() if line.startswith("Tiny_test")][0].endswith("cached")


def test_predict_takes_names_and_works_offline_once_cached(fake_hub, env, capsys, monkeypatch):
    """predict hands the resolved cached file to the loader; a failure is one line, exit 2."""
    seen = []

    def load(path, *, device, max_disp):
        seen.append(path)
        raise monsterpp.CheckpointError("stop here")

    left = os.path.join(os.path.dirname(__file__), "..", "..", "assets", "sample", "left.png")
    rc, _, err = run_cli(capsys, "predict", "--weights", "Tiny_test", "--left", left, "--right", left,
                         "--out", env / "o", load=load)
    assert rc == 2 and seen and open(seen[0], "rb").read() == CONTENT
    assert err.strip().splitlines()[-1] == f"monsterpp: error: checkpoint {seen[0]} does not fit: stop here"
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    register(monkeypatch, sha256=None)  # still cached: offline use works
    rc, _, _ = run_cli(capsys, "predict", "--weights", "Tiny_test", "--left", left, "--right", left,
                       "--out", env / "o", load=load)
    assert rc == 2 and len(seen) == 2 and seen[1] == seen[0]


def test_command_line_names_the_flag_when_a_name_cannot_be_had(fake_hub, env, capsys, monkeypatch):
    """Offline and not cached, or the hub unreachable: the library names `weights`, the command line --weights."""
    left = os.path.join(os.path.dirname(__file__), "..", "..", "assets", "sample", "left.png")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    rc, _, err = run_cli(capsys, "predict", "--weights", "Tiny_test", "--left", left, "--right", left,
                         "--out", env / "o")
    line = err.strip().splitlines()[-1]
    assert rc == 2 and "HF_HUB_OFFLINE is set" in line and "--weights PATH" in line and "`" not in line
    monkeypatch.delenv("HF_HUB_OFFLINE")
    fake_hub.close()
    rc, _, err = run_cli(capsys, "predict", "--weights", "Tiny_test", "--left", left, "--right", left,
                         "--out", env / "o")
    line = err.strip().splitlines()[-1]
    assert rc == 2 and "check the connection and run again" in line and "--weights PATH" in line
