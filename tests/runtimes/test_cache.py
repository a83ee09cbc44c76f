"""The runtimes' export cache (monsterpp.runtimes.cache): keys, atomic artefacts, manifests, list/clear,
and ``monsterpp cache`` (monsterpp.cli.cache). No export here: artefacts are written by hand."""

import hashlib
import json
import os

import pytest

from monsterpp.cli import main
from monsterpp.runtimes.cache import (CacheCorruptError, CacheEntry, CacheKey, cache_root, clear_entries,
                                      file_sha256_cached, list_entries)


def _key(**kw):
    base = dict(weights="ab" * 32, variant="rt", encoder="vits", iters=4, max_disp=192, shape=(96, 320))
    return CacheKey(**dict(base, **kw))


def _entry(root, **kw):
    entry = CacheEntry(root, _key(**kw))
    with entry.building("onnx", exporter="test") as tmp:
        (tmp / "model.onnx").write_bytes(b"graph bytes " * 100)
    return entry


def test_every_field_of_the_key_changes_the_entry():
    base = _key()
    others = [_key(weights="cd" * 32), _key(variant="monster"), _key(encoder="vitl"), _key(iters=5),
              _key(max_disp=256), _key(shape=(128, 320)), _key(shape=None), _key(opset=17), _key(confidence=True),
              _key(warm_start=True), _key(batch=2)]
    names = {k.name for k in others} | {base.name}
    assert len(names) == len(others) + 1
    assert base.name == _key().name and base.name.startswith("rt-vits-96x320-it4-")
    assert _key(shape=None).name.startswith("rt-vits-dyn-it4-")
    assert CacheKey.from_dict(json.loads(json.dumps(base.to_dict()))) == base
    assert CacheKey.from_dict(_key(shape=None).to_dict()).shape is None


def test_cache_root_follows_monsterpp_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("MONSTERPP_CACHE", str(tmp_path / "state"))
    assert cache_root() == tmp_path / "state" / "runtimes"
    assert cache_root(tmp_path / "x") == tmp_path / "x"


def test_an_artefact_appears_complete_or_not_at_all(tmp_path):
    entry = CacheEntry(tmp_path, _key())
    with pytest.raises(RuntimeError, match="export failed"):
        with entry.building("onnx") as tmp:
            (tmp / "model.onnx").write_bytes(b"half a graph")
            raise RuntimeError("export failed")
    assert not entry.has("onnx") and not (entry.path / "onnx").exists()
    assert [p.name for p in entry.path.iterdir()] == ["key.json"]  # no temporary folder left behind
    entry = _entry(tmp_path)
    manifest = entry.verify("onnx")
    assert manifest["exporter"] == "test" and manifest["files"]["model.onnx"]["size"] == 1200
    assert CacheEntry.open(entry.path).key == _key()


def test_a_damaged_file_is_found(tmp_path):
    entry = _entry(tmp_path)
    graph = entry.artefact("onnx") / "model.onnx"
    data = bytearray(graph.read_bytes())
    data[10] ^= 0xFF  # same size, other bytes
    graph.write_bytes(bytes(data))
    with pytest.raises(CacheCorruptError, match=r"onnx/model.onnx does not match the sha256 its manifest records"):
        entry.verify("onnx")
    graph.write_bytes(b"short")
    with pytest.raises(CacheCorruptError, match=r"onnx/model.onnx has 5 bytes instead of 1200"):
        entry.verify("onnx")
    graph.unlink()
    with pytest.raises(CacheCorruptError, match="onnx/model.onnx is missing"):
        entry.verify("onnx")
    with pytest.raises(FileNotFoundError, match="has no openvino artefact"):
        entry.verify("openvino")
    # Rebuilding replaces the damaged artefact in one rename.
    with entry.building("onnx") as tmp:
        (tmp / "model.onnx").write_bytes(b"new graph")
    assert entry.verify("onnx")["files"]["model.onnx"]["size"] == 9


def test_list_and_clear(tmp_path):
    a, b = _entry(tmp_path), _entry(tmp_path, iters=8)
    assert [e.path.name for e in list_entries(tmp_path)] == sorted([a.path.name, b.path.name])
    with pytest.raises(FileNotFoundError, match="matches 2 entries"):
        clear_entries(["rt-vits"], tmp_path)
    with pytest.raises(FileNotFoundError, match="'nope' matches no entry"):
        clear_entries(["nope"], tmp_path)
    assert clear_entries([b.path.name[:len("rt-vits-96x320-it8")]], tmp_path) == [b.path.name]
    assert [e.path.name for e in list_entries(tmp_path)] == [a.path.name]
    assert clear_entries(None, tmp_path) == [a.path.name] and list_entries(tmp_path) == []
    assert list_entries(tmp_path / "none") == []


def test_weights_hash_is_remembered_and_follows_the_file(tmp_path):
    w = tmp_path / "w.pth"
    w.write_bytes(b"weights one")
    first = file_sha256_cached(w, tmp_path / "cache")
    assert first == file_sha256_cached(w, tmp_path / "cache")
    assert len(list((tmp_path / "cache" / ".hashes").iterdir())) == 1
    w.write_bytes(b"weights two, longer")  # another size: hashed again
    second = file_sha256_cached(w, tmp_path / "cache")
    assert second == hashlib.sha256(b"weights two, longer").hexdigest()
    w.write_bytes(b"weights 2w0, longer")  # same size: the modification time tells
    os.utime(w, ns=(1, 1))
    assert file_sha256_cached(w, tmp_path / "cache") == hashlib.sha256(b"weights 2w0, longer").hexdigest()


def test_cli_cache_list_and_clear(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MONSTERPP_CACHE", str(tmp_path))
    root = tmp_path / "runtimes"
    assert main(["cache", "list"]) == 0
    assert capsys.readouterr().out == f"monsterpp cache: no entries in {root}\n"
    a = _entry(root)
    assert main(["cache", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"monsterpp cache: 1 entry in {root}"
    assert out[1].split()[0] == a.path.name and "rt vits, 96x320, 4 iterations, max_disp 192" in out[1]
    assert out[1].rstrip().endswith("[onnx]") and f"weights {'ab' * 6}" in out[1]
    assert main(["cache", "list", "--json"]) == 0
    (listed,) = json.loads(capsys.readouterr().out)
    assert listed["name"] == a.path.name and listed["key"]["shape"] == "96x320" and listed["artefacts"] == ["onnx"]
    assert main(["cache", "clear", "nope"]) == 2
    assert "monsterpp: error: cache entry 'nope' matches no entry" in capsys.readouterr().err
    assert main(["cache", "clear"]) == 0
    assert capsys.readouterr().out == f"monsterpp cache: removed 1 entry from {root}\n  {a.path.name}\n"
    assert not a.path.exists()


def test_cli_runtime_options_refuse_what_does_not_apply(tmp_path, capsys, monkeypatch):
    import numpy as np

    from monsterpp.io.formats import write_image

    from _support.cli import one_error

    monkeypatch.setenv("MONSTERPP_CACHE", str(tmp_path / "cache"))
    img = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    write_image(tmp_path / "l.png", img)
    write_image(tmp_path / "r.png", img)
    pair = ["predict", "--left", str(tmp_path / "l.png"), "--right", str(tmp_path / "r.png"), "--out", str(tmp_path / "o")]
    assert main(pair + ["--dynamic-shape"]) == 2
    assert one_error(capsys.readouterr().err) == ("monsterpp: error: --dynamic-shape applies to --runtime onnxruntime "
                                                  "or openvino")
    assert main(pair + ["--precision", "int8"]) == 2
    assert one_error(capsys.readouterr().err) == ("monsterpp: error: --runtime torch does not run --precision int8 "
                                                  "(--runtime openvino); it runs fp32, bf16")
    assert main(pair + ["--runtime", "onnxruntime", "--precision", "bf16"]) == 2
    assert one_error(capsys.readouterr().err) == ("monsterpp: error: --runtime onnxruntime does not run --precision "
                                                  "bf16 (--runtime openvino or torch); it runs fp32")
    assert not (tmp_path / "o").exists() and not (tmp_path / "cache").exists()  # nothing written, nothing exported


def test_an_entry_of_an_older_export_format_is_replaced_with_one_log_line(tmp_path, monkeypatch, caplog):
    import logging

    from monsterpp.runtimes import build
    from monsterpp.runtimes.cache import EXPORT_FORMAT, older_formats

    old = _entry(tmp_path, format=EXPORT_FORMAT - 1)
    other = _entry(tmp_path, format=EXPORT_FORMAT - 1, shape=(128, 320))  # another key: left alone
    key = _key()
    assert old.path != CacheEntry(tmp_path, key).path and old.path.name.split("-")[:4] == key.name.split("-")[:4]
    assert older_formats(tmp_path, key) == [old.path]
    exported = []

    def export(entry, model):
        exported.append(entry.key)
        with entry.building("onnx", exporter="test") as tmp:
            (tmp / "model.onnx").write_bytes(b"new graph")

    monkeypatch.setattr(build, "_build_onnx", export)
    caplog.set_level(logging.INFO, logger="monsterpp")
    entry = build.ensure_artefact(None, key, "onnxruntime", cache_dir=tmp_path)
    assert exported == [key] and entry.verify("onnx")
    assert [r.getMessage() for r in caplog.records] == [
        f"the runtime cache entry {old.path.name} is of an older export format; exporting it again (once)"]
    assert not old.path.exists() and other.path.exists()
    caplog.clear()
    build.ensure_artefact(None, key, "onnxruntime", cache_dir=tmp_path)  # in place now: nothing to say or do
    assert caplog.records == [] and exported == [key]
