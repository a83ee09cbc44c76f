"""Weights from a plain URL (a GitHub release asset, such as MiDaS's), with the hub's rules.

The file goes to ``$MONSTERPP_CACHE/downloads/NAME/FILE``. The bytes arrive in ``FILE.part``; an
interrupted transfer resumes from where it stopped (``Range: bytes=N-``, up to :data:`ATTEMPTS` attempts
in one call); if it still fails, the partial file is removed, so the next run starts afresh. The finished
file is verified against the registry's sha256 and size when it records them; where the publisher gives
none, the first download's sha256 and size are recorded beside the file (``FILE.sha256.json``) and every
later use is checked against that record (the size and modification time first, the hash when they
changed). Offline (``HF_HUB_OFFLINE=1``) nothing is fetched; the licence is shown once per file.
"""

from __future__ import annotations

import json
import os
import time
import urllib.error
import urllib.request
from http.client import HTTPException
from pathlib import Path
from typing import Optional

from monsterpp.core.errors import WeightsError, WeightsIntegrityError
from monsterpp.io.formats import atomic_write

from .catalogue import Release
from .env import file_sha256, is_offline, show_licence_once, size_text, state_dir

__all__ = ["download_dir", "cached_url_file", "fetch_url", "ATTEMPTS"]

ATTEMPTS = 3
_BLOCK = 1 << 20


def download_dir(entry: Release) -> Path:
    """Where a plain-URL entry's file lives."""
    return state_dir() / "downloads" / entry.name


def _target(entry: Release) -> Path:
    return download_dir(entry) / os.path.basename(entry.filename)


def _record(path: Path) -> Path:
    return path.with_name(path.name + ".sha256.json")


def cached_url_file(entry: Release) -> Optional[Path]:
    """The downloaded file of ``entry``, or ``None`` (never touches the network)."""
    path = _target(entry)
    return path if path.is_file() else None


def _manual(entry: Release) -> str:
    size = size_text(entry)
    return (f"download {entry.url()}{f' ({size})' if size else ''} by hand and pass its path "
            "with `weights` PATH")


def _transfer(url: str, part: Path) -> None:
    """One attempt: append to ``part`` from where it ends (a server without ranges restarts it)."""
    have = part.stat().st_size if part.exists() else 0
    req = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
    with urllib.request.urlopen(req, timeout=60) as resp:
        mode = "ab" if have and resp.status == 206 else "wb"
        with open(part, mode) as f:
            for block in iter(lambda: resp.read(_BLOCK), b""):
                f.write(block)
        expected = resp.headers.get("Content-Length")
        if expected is not None and part.stat().st_size < int(expected) + (have if mode == "ab" else 0):
            raise HTTPException("the connection closed before the announced length")


def fetch_url(entry: Release) -> Path:
    """Download ``entry`` from its ``direct_url`` unless it is there, verify it, show its licence once."""
    path = cached_url_file(entry)
    if path is not None:
        verify_url_file(entry, path)
        show_licence_once(entry)
        return path
    if is_offline():
        raise WeightsError(f"{entry.name} is not downloaded ({_target(entry)}) and HF_HUB_OFFLINE is set, so it "
                           f"cannot be fetched: unset HF_HUB_OFFLINE and run again, or {_manual(entry)}")
    target = _target(entry)
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + ".part")
    error: Optional[BaseException] = None
    for _ in range(ATTEMPTS):
        try:
            _transfer(entry.url(), part)
            error = None
            break
        except urllib.error.HTTPError as e:
            part.unlink(missing_ok=True)
            raise WeightsError(f"cannot download {entry.url()}: the server answered {e.code} ({e.reason}); "
                               + _manual(entry)) from None
        except (urllib.error.URLError, HTTPException, OSError) as e:
            error = e  # resumed by the next attempt
    if error is not None:
        part.unlink(missing_ok=True)
        reason = getattr(error, "reason", None) or error
        raise WeightsError(f"could not download {entry.url()} ({reason}); nothing was kept, run the same command "
                           f"again to retry, or {_manual(entry)}") from None
    os.replace(part, target)
    verify_url_file(entry, target)
    show_licence_once(entry)
    return target


def verify_url_file(entry: Release, path: Path) -> None:
    """Check ``path`` against the registry's sha256 / size, or against the record of its first download
    (written now when there is none); a file that fails is removed."""
    st = path.stat()
    record = None
    try:
        record = json.loads(_record(path).read_text())
    except (OSError, ValueError):
        pass
    expected_sha = entry.sha256.lower() if entry.sha256 else (record or {}).get("sha256")
    expected_size = entry.size if entry.size is not None else (record or {}).get("size")
    if record and record.get("mtime_ns") == st.st_mtime_ns and record.get("size") == st.st_size \
            and (expected_sha is None or record.get("sha256") == expected_sha):
        return  # verified before and unchanged since
    sha = file_sha256(path)
    problem = None
    if expected_size is not None and st.st_size != expected_size:
        problem = f"it has {st.st_size} bytes instead of {expected_size}"
    elif expected_sha is not None and sha != expected_sha:
        problem = f"sha256 mismatch: {sha} instead of {expected_sha}"
    if problem:
        path.unlink(missing_ok=True)
        _record(path).unlink(missing_ok=True)
        source = "the registry's" if entry.sha256 else "its first download's"
        raise WeightsIntegrityError(f"{entry.filename} failed verification against {source} values ({problem}); it "
                                    f"was removed ({path}); run again to download it afresh")
    with atomic_write(_record(path)) as f:
        f.write(json.dumps({"name": entry.name, "url": entry.url(), "sha256": sha, "size": st.st_size,
                            "mtime_ns": st.st_mtime_ns, "verified_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                            "checked_against": "registry" if entry.sha256 else "first download"},
                           indent=1).encode())
