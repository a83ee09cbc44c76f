"""Where weights live on this machine and what the environment says about fetching them: the Hugging Face
cache, this package's state folder (``$MONSTERPP_CACHE``), offline mode, the embedded default's file;
hashing; the licence notice shown once per file.

The environment is read at call time, not import time: ``HF_HOME`` / ``HF_HUB_CACHE`` (where the hub
cache is), ``HF_ENDPOINT`` (which hub), ``HF_HUB_OFFLINE=1`` (never download), and ours:
``MONSTERPP_DEFAULT_WEIGHTS`` (use this file as the embedded default, e.g. in tests) and
``MONSTERPP_CACHE`` (verification records, licence markers and files that come from plain URLs;
default ``$HF_HOME/monsterpp``, outside the hub cache so that ``hf cache`` tools see only their own layout).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

from monsterpp.core.types import PathLike

from .catalogue import Release

__all__ = ["DEFAULT_WEIGHTS_ENV", "STATE_ENV", "hub_cache_dir", "state_dir", "hub_endpoint", "is_offline",
           "embedded_path", "file_sha256", "size_text", "show_licence_once"]

log = logging.getLogger("monsterpp")

DEFAULT_WEIGHTS_ENV = "MONSTERPP_DEFAULT_WEIGHTS"
STATE_ENV = "MONSTERPP_CACHE"
_DEFAULT_ENDPOINT = "https://huggingface.co"


def _hf_home() -> Path:
    home = os.environ.get("HF_HOME") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "huggingface")
    return Path(os.path.expandvars(os.path.expanduser(home)))


def hub_cache_dir() -> Path:
    """The Hugging Face hub cache, as ``huggingface_hub`` resolves it (``HF_HUB_CACHE``, else ``$HF_HOME/hub``)."""
    cache = os.environ.get("HF_HUB_CACHE") or os.environ.get("HUGGINGFACE_HUB_CACHE")
    return Path(os.path.expandvars(os.path.expanduser(cache))) if cache else _hf_home() / "hub"


def state_dir() -> Path:
    """This package's state folder: ``$MONSTERPP_CACHE``, else ``$HF_HOME/monsterpp``."""
    state = os.environ.get(STATE_ENV)
    return Path(os.path.expanduser(state)) if state else _hf_home() / "monsterpp"


def hub_endpoint() -> str:
    return (os.environ.get("HF_ENDPOINT") or _DEFAULT_ENDPOINT).rstrip("/")


def is_offline() -> bool:
    """``HF_HUB_OFFLINE`` (or the older ``TRANSFORMERS_OFFLINE``) set to 1/true/yes/on."""
    value = os.environ.get("HF_HUB_OFFLINE") or os.environ.get("TRANSFORMERS_OFFLINE") or ""
    return value.strip().upper() in ("1", "ON", "YES", "TRUE")


def embedded_path() -> Path:
    """The embedded default file: ``$MONSTERPP_DEFAULT_WEIGHTS`` if set, else the package's own."""
    override = os.environ.get(DEFAULT_WEIGHTS_ENV)
    if override:
        return Path(os.path.expanduser(override))
    return Path(__file__).resolve().parent / "monsterpp_tiny.safetensors"


def file_sha256(path: PathLike) -> str:
    """The SHA-256 of a file's bytes, as hex (read in 4 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def size_text(entry: Release) -> str:
    """The file's size for people (``1.56 GB``), or the registry's hint, or ``""``."""
    if entry.size:
        return f"{entry.size / 1e9:.2f} GB" if entry.size >= 1e8 else f"{entry.size / 1e6:.1f} MB"
    return entry.size_hint


def show_licence_once(entry: Release) -> None:
    """Say the licence (a warning of the ``monsterpp`` logger) the first time this file is used on this machine."""
    marker = state_dir() / "licence-shown" / entry.name
    if marker.exists():
        return
    lic = entry.licence
    log.warning("weights %s (%s) are licensed under the %s%s: %s. Full terms: %s (shown once per machine)",
                entry.name, entry.filename, lic.name, "" if lic.commercial_use else " (NON-COMMERCIAL)", lic.summary,
                lic.url)
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(f"{lic.spdx}\n")
    except OSError:
        pass  # a read-only state dir means the notice is shown every time, which is harmless
