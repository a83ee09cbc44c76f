"""Every command's outputs against the snapshot recorded before the stream pipeline replaced the per-source
loops (``tests/_support/snapshot.py``): the same files, byte for byte, and the same printed lines.

The fake model computes with elementwise arithmetic only, so its outputs do not depend on the CPU's float
kernels; the files are compared by sha256. Should a machine's libraries still encode one differently (a
PNG or video encoder of another version), the failure names the file and shows both descriptions, the
array statistics included, so the cause is visible.
"""

from __future__ import annotations

import json
import os

import pytest

from _support.snapshot import SNAPSHOT, run_commands, run_default_model

pytest.importorskip("rosbags", reason="the snapshot covers the bag commands (pip install 'monsterpp[ros]')")
pytest.importorskip("av", reason="the snapshot covers the video command (pip install av)")


def _write(key, value):
    data = json.loads(SNAPSHOT.read_text()) if SNAPSHOT.is_file() else {}
    data[key] = value
    SNAPSHOT.parent.mkdir(parents=True, exist_ok=True)
    SNAPSHOT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    pytest.skip(f"wrote {key} into {SNAPSHOT}")


def _assert_same_files(got, want, *, exact=True):
    assert sorted(got) == sorted(want)
    if exact:
        changed = {k: (want[k], got[k]) for k in want if got[k]["sha256"] != want[k]["sha256"]}
    else:  # another CPU: the real model's floats differ in their last bits
        changed = {k: (want[k], got[k]) for k in want if "stats" in want[k] and (
            got[k]["shape"] != want[k]["shape"] or got[k]["stats"][0] != want[k]["stats"][0]
            or any(abs(a - b) > 1e-3 * max(1.0, abs(b)) for a, b in zip(got[k]["stats"][1:], want[k]["stats"][1:])))}
    assert not changed, json.dumps(changed, indent=1)


def test_every_command_matches_the_snapshot(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("MONSTERPP_WEIGHTS", raising=False)
    got = run_commands(tmp_path, capsys)
    if os.environ.get("MONSTERPP_WRITE_SNAPSHOT") == "1":
        _write("commands", got)
    want = json.loads(SNAPSHOT.read_text())["commands"]
    for name in sorted(set(want) - {"files"}):
        assert got[name] == want[name], name
    _assert_same_files(got["files"], want["files"])


def test_the_default_model_matches_byte_for_byte_on_the_recording_cpu(tmp_path, capsys, monkeypatch):
    """The real network: byte-identical on the CPU the record was made on, within 1e-3 elsewhere."""
    monkeypatch.delenv("MONSTERPP_WEIGHTS", raising=False)
    got = run_default_model(tmp_path, capsys)
    if os.environ.get("MONSTERPP_WRITE_SNAPSHOT") == "1":
        _write("default_model", got)
    want = json.loads(SNAPSHOT.read_text())["default_model"]
    same_cpu = got["cpu"] == want["cpu"]
    for name in ("pairs", "video"):
        if same_cpu:
            assert got[name] == want[name], name
        else:
            assert got[name]["rc"] == want[name]["rc"] == 0
    _assert_same_files(got["files"], want["files"], exact=same_cpu)
