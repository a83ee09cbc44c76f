"""Weights by name: fetch, cache, verify, and show the licence once.

:func:`resolve_weights` turns what a user passes as ``--weights`` into a local file:

* an existing path is returned as it is (nothing is checked or written);
* ``default`` (or ``monsterpp_tiny``) is the file shipped inside the package (no network, ever);
* any other registered name (:data:`monsterpp.weights.catalogue.WEIGHTS`, case-insensitive, with or without
  ``.pth``) is looked up in the standard Hugging Face cache first and, only if it is not there,
  downloaded with :func:`huggingface_hub.hf_hub_download` into that cache.

The environment is read at call time, not import time: ``HF_HOME`` / ``HF_HUB_CACHE`` (where the cache
is), ``HF_ENDPOINT`` (which hub), ``HF_HUB_OFFLINE=1`` (never download), and ours:
``MONSTERPP_DEFAULT_WEIGHTS`` (use this file as the embedded default, e.g. in tests) and
``MONSTERPP_CACHE`` (where the markers below live; default ``$HF_HOME/monsterpp``, outside the hub
cache so that ``hf cache`` tools see only their own layout).

Every file is verified before use: against the sha256 and size the registry records, or, where the
registry does not know them, against the sha256 the hub reports (the file's Git LFS object id, which the
cache uses as the blob name) and the size ``huggingface_hub`` checked while downloading. A file that fails
is removed from the cache and a :class:`~monsterpp.core.errors.WeightsIntegrityError` says so. Hashing a 1.5 GB
file takes seconds, so a verified file gets a small record (size, modification time, sha256) and is only
hashed again if those change. The licence is printed to stderr the first time each file is used on this
machine (a marker per file), as a warning of the ``monsterpp`` logger.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import re
import time
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Type

from monsterpp.core.errors import WeightsError, WeightsIntegrityError, WeightsNotFoundError
from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write

from .catalogue import Release, find_weights, weights_names
from .env import (DEFAULT_WEIGHTS_ENV, STATE_ENV, embedded_path, file_sha256, hub_cache_dir, hub_endpoint, is_offline,
                  show_licence_once, size_text, state_dir)

__all__ = [
    "DEFAULT_WEIGHTS_ENV",
    "STATE_ENV",
    "resolve_weights",
    "resolve_entry",
    "download",
    "cached_path",
    "embedded_path",
    "hub_cache_dir",
    "hub_endpoint",
    "is_offline",
    "local_status",
    "file_sha256",
    "size_text",
]


_SHA256 = re.compile(r"[0-9a-f]{64}")
_LFS_POINTER = b"version https://git-lfs"


# ------------------------------------------------------------------------------------- resolving
def _looks_like_path(spec: str) -> bool:
    return os.sep in spec or (os.altsep is not None and os.altsep in spec) or spec.startswith(("~", "."))


def resolve_weights(name_or_path: PathLike, *, allow_download: bool = True, kind: Optional[str] = None) -> Path:
    """A local file for ``name_or_path``: an existing path as is, else a registered name (downloaded into
    the Hugging Face cache on first use, unless ``allow_download`` is False or ``HF_HUB_OFFLINE`` is set).

    ``kind`` (``"stereo"`` or ``"mono"``) refuses a registered name of the other kind with a line that
    says where it belongs (a monocular prior's file is ``mono_weights``, not a model).

    Raises :class:`~monsterpp.core.errors.WeightsNotFoundError` (a ``FileNotFoundError``) for a path that does
    not exist and is no registered name, :class:`~monsterpp.core.errors.WeightsError` when the file cannot be
    had (offline and not cached, network failure) and :class:`~monsterpp.core.errors.WeightsIntegrityError`
    when it fails verification; every message says what to do.
    """
    spec = os.fspath(name_or_path)
    if os.path.isfile(spec):
        return Path(spec)
    entry = None if _looks_like_path(spec) else find_weights(spec)
    if entry is None:
        known = ", ".join(weights_names(kind))
        if os.path.exists(spec):
            raise WeightsNotFoundError(f"checkpoint {spec} is a folder, not a file")
        hint = "" if _looks_like_path(spec) else f", and no registered weights are called {spec!r}"
        raise WeightsNotFoundError(
            f"checkpoint not found: {spec} (no such file{hint}); pass a checkpoint file or a registered name: "
            f"{known} (monsterpp weights list)")
    if kind is not None and entry.kind != kind:
        raise WeightsError(_wrong_kind(entry))
    return resolve_entry(entry, allow_download=allow_download)


def _wrong_kind(entry: Release) -> str:
    name = entry.aliases[0] if entry.aliases else entry.name
    if entry.kind == "mono":
        return (f"{name} is the official file of a monocular prior ({entry.describe_model()}), not a MonSter++ "
                f"model: use it as the prior's weights (Python: create_model(..., mono={entry.prior!r}, "
                f"mono_weights={name!r}); training: model.mono={entry.prior} model.mono_weights={name})")
    return (f"{name} is a MonSter++ model ({entry.describe_model()}), not a monocular prior's file: load it with "
            f"load_model({name!r}) or pass it as `weights`")


def resolve_entry(entry: Release, *, allow_download: bool = True) -> Path:
    """The local file of a registry entry (see :func:`resolve_weights`)."""
    if entry.embedded:
        return _embedded(entry)
    if entry.direct_url is not None:
        from .http import cached_url_file, fetch_url

        if not allow_download and cached_url_file(entry) is None:
            raise WeightsError(f"{entry.name} is not downloaded yet; run: monsterpp weights download {entry.name}")
        return fetch_url(entry)
    path = cached_path(entry)
    if path is not None:
        _verify_cached(entry, path)
        show_licence_once(entry)
        return path
    if not allow_download:
        raise WeightsError(
            f"{entry.name} is not downloaded yet (not in the Hugging Face cache {hub_cache_dir()}); "
            f"run: monsterpp weights download {entry.name}")
    return _fetch(entry)


def download(entry: Release) -> Path:
    """Make sure a registry entry is on this machine (the cache is used if it holds the file, else it is
    downloaded), verified, its licence shown once; returns the local file."""
    return resolve_entry(entry, allow_download=True)


def _embedded(entry: Release) -> Path:
    path = embedded_path()
    overridden = bool(os.environ.get(DEFAULT_WEIGHTS_ENV))
    if not path.is_file():
        how = (f"${DEFAULT_WEIGHTS_ENV} names it" if overridden else
               "it ships with the package; in a source checkout it is committed once the default model is trained")
        raise WeightsError(
            f"the default weights file is missing: {path} ({how}); pass `weights` PATH or a registered name "
            f"such as Mix_all_large (monsterpp weights list)")
    with open(path, "rb") as f:
        head = f.read(len(_LFS_POINTER))
    if head == _LFS_POINTER:
        raise WeightsError(f"the default weights file {path} is a Git LFS pointer, not the weights; "
                           "fetch the real file with: git lfs pull")
    # The registry's size and sha256 describe the packaged file; an override is some other file by intent.
    if not overridden and (entry.sha256 or entry.size):
        problem = _check_file(path, entry.sha256, entry.size)
        if problem:
            raise WeightsIntegrityError(
                f"the default weights file {path} is damaged: {problem} (the registry's values); "
                "restore it from the repository (git checkout -- src/monsterpp/weights) or reinstall monsterpp")
    show_licence_once(entry)
    return path


# --------------------------------------------------------------------------------- the hub cache
def cached_path(entry: Release) -> Optional[Path]:
    """The cached file of a hub entry, or ``None`` if it is not in the cache (never touches the network)."""
    if entry.direct_url is not None:
        from .http import cached_url_file

        return cached_url_file(entry)
    from huggingface_hub import try_to_load_from_cache

    found = try_to_load_from_cache(entry.repo_id, entry.filename, cache_dir=str(hub_cache_dir()),
                                   revision=entry.revision, repo_type=entry.repo_type)
    return Path(found) if isinstance(found, str) and os.path.isfile(found) else None


def local_status(entry: Release) -> Tuple[str, Optional[Path]]:
    """``("embedded" | "cached" | "missing" | "not downloaded", path or None)`` without network or hashing."""
    if entry.embedded:
        path = embedded_path()
        return ("embedded", path) if path.is_file() else ("missing", None)
    path = cached_path(entry)
    return ("cached", path) if path is not None else ("not downloaded", None)


def _transport_errors() -> Tuple[Type[BaseException], ...]:
    """The HTTP client's own exception bases (``huggingface_hub`` has used requests, httpx and httpx2)."""
    errors: list = [OSError]
    for module, attr in (("httpx2", "HTTPError"), ("httpx", "HTTPError"), ("requests", "RequestException")):
        try:
            errors.append(getattr(importlib.import_module(module), attr))
        except (ImportError, AttributeError):
            pass
    return tuple(errors)


def _reason(error: BaseException) -> str:
    """The innermost useful message of a chained error, on one line."""
    seen = error
    while seen.__cause__ is not None and not str(seen).strip():
        seen = seen.__cause__
    cause = error.__cause__
    text = " ".join(str(seen).split()) or type(seen).__name__
    if cause is not None and cause is not seen:
        text += f" ({' '.join(str(cause).split()) or type(cause).__name__})"
    return text[:300]


def _manual(entry: Release, lead: str = "or ") -> str:
    size = size_text(entry)
    return (f"{lead}download {entry.url(hub_endpoint())}{f' ({size})' if size else ''} by hand and pass its path "
            "with `weights` PATH")


def _fetch(entry: Release) -> Path:
    """Download a hub entry that is not in the cache yet into the Hugging Face cache, verify it and show its
    licence once; returns the cached file."""
    cache = hub_cache_dir()
    if is_offline():
        raise WeightsError(
            f"{entry.name} is not in the Hugging Face cache ({cache}) and HF_HUB_OFFLINE is set, so it cannot be "
            f"downloaded: unset HF_HUB_OFFLINE and run again (or monsterpp weights download {entry.name}), "
            + _manual(entry))
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import (HfHubHTTPError, LocalEntryNotFoundError, OfflineModeIsEnabled,
                                        RepositoryNotFoundError, RevisionNotFoundError)

    from monsterpp.version import __version__

    where = f"{entry.repo_id}/{entry.filename} from {hub_endpoint()}"
    try:
        found = hf_hub_download(entry.repo_id, entry.filename, revision=entry.revision, cache_dir=str(cache),
                                repo_type=entry.repo_type, endpoint=hub_endpoint(), library_name="monsterpp",
                                library_version=__version__)
    except OfflineModeIsEnabled:
        # huggingface_hub read HF_HUB_OFFLINE when it was imported; the variable has changed since.
        raise WeightsError(f"{entry.name} is not cached and huggingface_hub is in offline mode; "
                           + _manual(entry)) from None
    except (RepositoryNotFoundError, RevisionNotFoundError, HfHubHTTPError) as e:
        status = getattr(getattr(e, "response", None), "status_code", None)
        raise WeightsError(f"cannot download {where}: the hub answered {status or 'an error'} "
                           f"({_reason(e)}); " + _manual(entry, lead="")) from None
    except LocalEntryNotFoundError as e:
        # huggingface_hub's wording for "could not reach the hub, and not in the cache".
        raise WeightsError(f"could not download {where} ({_reason(e.__cause__ or e)}) and it is not in the Hugging Face cache "
                           f"({cache}); check the connection and run again, " + _manual(entry)) from None
    except _transport_errors() as e:
        # The transfer broke off after huggingface_hub's own retries (it resumes with Range requests);
        # its partial file is gone, so the next attempt starts afresh.
        raise WeightsError(f"the download of {where} was interrupted ({_reason(e)}); nothing was kept in the "
                           f"cache, run the same command again to retry, " + _manual(entry)) from None
    path = Path(found)
    _verify_download(entry, path)
    show_licence_once(entry)
    return path


# ---------------------------------------------------------------------------------- verification
def _check_file(path: Path, sha256: Optional[str], size: Optional[int]) -> Optional[str]:
    """What is wrong with ``path`` against the expected values, or ``None``."""
    actual = path.stat().st_size
    if size is not None and actual != size:
        return f"it has {actual} bytes instead of {size}"
    if sha256 is not None:
        digest = file_sha256(path)
        if digest != sha256.lower():
            return f"sha256 mismatch: {digest} instead of {sha256.lower()}"
    return None


def _hub_sha256(path: Path) -> Optional[str]:
    """The sha256 the hub reported for a cached file: the Hugging Face cache names the blob of a Git LFS
    file after its LFS object id, which is the sha256 of the content (small files in git get a sha1)."""
    blob = os.path.basename(os.path.realpath(path))
    return blob if _SHA256.fullmatch(blob) else None


def _record_path(path: Path) -> Path:
    key = hashlib.sha1(os.path.realpath(path).encode("utf-8", "surrogateescape")).hexdigest()
    return state_dir() / "verified" / f"{key}.json"


def _read_record(path: Path) -> Optional[Dict[str, Any]]:
    try:
        with open(_record_path(path)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _write_record(path: Path, record: Dict[str, Any]) -> None:
    target = _record_path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(target) as f:
            f.write((json.dumps(record, indent=1, sort_keys=True) + "\n").encode())
    except OSError:
        pass  # a read-only state dir only costs a re-hash next time


def _expected(entry: Release, path: Path) -> Tuple[Optional[str], Optional[int], str]:
    """(sha256, size, where they come from) to check ``path`` against."""
    if entry.sha256:
        return entry.sha256.lower(), entry.size, "the registry's"
    hub_sha = _hub_sha256(path)
    if hub_sha:
        return hub_sha, entry.size, "the hub-reported"
    return None, entry.size, "no known"


def _verify_download(entry: Release, path: Path) -> None:
    sha, size, source = _expected(entry, path)
    hub_sha = _hub_sha256(path)
    if entry.sha256 and hub_sha and hub_sha != entry.sha256.lower():
        # The hub now serves another file under this name: say that rather than "corrupted".
        _evict(path)
        raise WeightsIntegrityError(
            f"{entry.repo_id}/{entry.filename} on the hub is no longer the recorded file (the hub reports sha256 "
            f"{hub_sha}, the registry records {entry.sha256}); it was removed from the cache. Pass a file you "
            "trust with `weights` PATH")
    # huggingface_hub has already compared the bytes received with the size the hub announced
    # (X-Linked-Size, else Content-Length) and fails the download otherwise, so this is the hub's size.
    _verify(entry, path, sha, size, source, hub_size=path.stat().st_size)


def _verify_cached(entry: Release, path: Path) -> None:
    sha, size, source = _expected(entry, path)
    record = _read_record(path)
    st = path.stat()
    if (record is not None and record.get("size") == st.st_size and record.get("mtime_ns") == st.st_mtime_ns
            and (sha is None or record.get("sha256") == sha) and (size is None or size == st.st_size)):
        return  # verified before and unchanged since
    _verify(entry, path, sha, size, source, hub_size=record.get("hub_size") if record else None)


def _verify(entry: Release, path: Path, sha: Optional[str], size: Optional[int], source: str,
            hub_size: Optional[int]) -> None:
    problem = _check_file(path, sha, size if size is not None else hub_size)
    if problem:
        _evict(path)
        raise WeightsIntegrityError(
            f"{entry.filename} failed verification against {source} values ({problem}), so it is corrupted or "
            f"incomplete; it was removed from the Hugging Face cache ({path}); run again to download it afresh")
    st = path.stat()
    _write_record(path, {
        "name": entry.name, "repo_id": entry.repo_id, "filename": entry.filename, "revision": entry.revision,
        "path": str(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns,
        "sha256": sha or file_sha256(path), "checked_against": source.replace("the ", "").replace("'s", ""),
        "hub_sha256": _hub_sha256(path), "hub_size": hub_size, "verified_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    })


def _evict(path: Path) -> None:
    """Remove a bad file from the Hugging Face cache: its blob and the snapshot link to it."""
    record = _record_path(path)  # keyed by the blob's real path, so taken before the link goes
    cache = os.path.realpath(hub_cache_dir()) + os.sep
    blob = os.path.realpath(path)
    link = os.path.join(os.path.realpath(os.path.dirname(path)), os.path.basename(path))
    for p in dict.fromkeys((link, blob)):  # the link first, then what it pointed to; both only inside the cache
        if p.startswith(cache):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass
    try:
        os.unlink(record)
    except OSError:
        pass
