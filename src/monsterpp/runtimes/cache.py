"""The export cache: exported graphs and compiled models under ``$MONSTERPP_CACHE/runtimes/``.

An **entry** is one exported graph, a folder named after its key::

    $MONSTERPP_CACHE/runtimes/
      monster-vitt-128x256-it6-3f9c0a1be2d45c77/     the entry (variant, encoder, shape, iterations, key hash)
        key.json                                    the key, readable (CacheKey.to_dict)
        onnx/         model.onnx  manifest.json     the ONNX graph (every runtime starts from it); a staged
                                                     entry (``-staged-``) holds begin.onnx, step-<kind>.onnx,
                                                     finish.onnx and stages.json instead
        openvino/     model.xml model.bin manifest.json     OpenVINO IR, float32 weights (fp32 and bf16 run it)
        openvino-int8/  model.xml model.bin manifest.json   the NNCF-quantised IR
        openvino-blobs/fp32-t2/ ...                  OpenVINO's compiled-model cache (CACHE_DIR), per precision
                                                     and thread count

The **key** (:class:`CacheKey`) is everything the graph depends on: the weights' content hash (the
file's sha256, or a hash of the state dict for a model built in Python), variant and encoder,
iterations (none for a staged entry, whose stage graphs serve every count), ``max_disp``, opset, the padded input size (or ``dynamic``), batch, and the graph's
interface (a confidence output, a warm-start input); a change to any of them is another entry, so
a graph is never reused for what it was not built from. The precision keys the compiled artefacts
inside an entry (``openvino``, ``openvino-int8``).

Every artefact folder is built beside its final place and renamed into it once complete, with a
``manifest.json`` recording each file's size and sha256; opening an artefact checks them, so a
truncated or altered file is found (:class:`CacheCorruptError`) and rebuilt, never run.

This module needs neither torch nor numpy: a deployment image reads entries with it
(:mod:`monsterpp.runtimes.deployed`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Tuple, Union

from monsterpp.core.errors import MonsterError

__all__ = ["CacheKey", "CacheEntry", "CacheCorruptError", "EXPORT_FORMAT", "cache_root", "list_entries",
           "older_formats", "clear_entries", "file_sha256_cached", "MANIFEST"]

#: Bumped whenever the export's graph changes for the same key (older entries are then misses).
EXPORT_FORMAT = 5
MANIFEST = "manifest.json"
STATE_ENV = "MONSTERPP_CACHE"  # the same variable as monsterpp.weights.hub.STATE_ENV


class CacheCorruptError(MonsterError):
    """A cache file whose size or sha256 is not the one its manifest records (or an unreadable manifest)."""


def cache_root(root: Optional[Union[str, "os.PathLike[str]"]] = None) -> Path:
    """Where entries live: ``root`` if given, else ``$MONSTERPP_CACHE/runtimes`` (default
    ``$HF_HOME/monsterpp/runtimes``, the state folder of :mod:`monsterpp.weights`)."""
    if root is not None:
        return Path(os.path.expanduser(os.fspath(root)))
    state = os.environ.get(STATE_ENV)
    if state:
        return Path(os.path.expanduser(state)) / "runtimes"
    home = os.environ.get("HF_HOME") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "huggingface")
    return Path(os.path.expanduser(home)) / "monsterpp" / "runtimes"


@dataclass(frozen=True)
class CacheKey:
    """What an exported graph depends on (module docstring). ``shape`` is ``(H, W)`` of the padded
    input, or ``None`` for a dynamic-shape graph."""

    weights: str
    variant: str
    encoder: str
    iters: int
    max_disp: int
    shape: Optional[Tuple[int, int]]
    opset: int = 18
    batch: int = 1
    confidence: bool = False
    warm_start: bool = False
    staged: bool = False
    format: int = EXPORT_FORMAT

    def to_dict(self) -> Dict[str, Any]:
        d = dataclasses.asdict(self)
        d["shape"] = "dynamic" if self.shape is None else f"{self.shape[0]}x{self.shape[1]}"
        return d

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "CacheKey":
        d = dict(d)
        shape = d.pop("shape")
        d["shape"] = None if shape == "dynamic" else tuple(int(v) for v in str(shape).split("x"))
        return cls(**d)

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    @property
    def name(self) -> str:
        """The entry's folder name: readable fields, then the key's hash."""
        size = "dyn" if self.shape is None else f"{self.shape[0]}x{self.shape[1]}"
        extra = ("-conf" if self.confidence else "") + ("-warm" if self.warm_start else "")
        iters = "staged" if self.staged else f"it{self.iters}"
        return f"{self.variant}-{self.encoder}-{size}-{iters}{extra}-{self.digest}"

    def describe(self) -> str:
        size = "dynamic shape" if self.shape is None else f"{self.shape[0]}x{self.shape[1]}"
        iters = "stage graphs (any iteration count)" if self.staged else f"{self.iters} iterations"
        what = [f"{self.variant} {self.encoder}", size, iters, f"max_disp {self.max_disp}"]
        if self.confidence:
            what.append("with confidence")
        if self.warm_start:
            what.append("warm start")
        return ", ".join(what)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


class CacheEntry:
    """One entry folder (``root / key.name``) and its artefacts (``onnx``, ``openvino``, ...)."""

    def __init__(self, root: Path, key: CacheKey) -> None:
        self.root, self.key = Path(root), key
        self.path = self.root / key.name

    @classmethod
    def open(cls, path: Union[str, "os.PathLike[str]"]) -> "CacheEntry":
        """The entry in folder ``path`` (its ``key.json`` read back)."""
        path = Path(path)
        try:
            key = CacheKey.from_dict(json.loads((path / "key.json").read_text()))
        except FileNotFoundError:
            raise FileNotFoundError(f"{path} is not a monsterpp cache entry (no key.json)") from None
        except (ValueError, TypeError, KeyError) as e:
            raise CacheCorruptError(f"cache entry {path} has an unreadable key.json ({e}); remove it "
                                    f"(monsterpp cache clear {path.name})") from None
        entry = cls(path.parent, key)
        entry.path = path
        return entry

    def artefact(self, name: str) -> Path:
        return self.path / name

    def has(self, name: str) -> bool:
        return (self.artefact(name) / MANIFEST).is_file()

    def verify(self, name: str) -> Dict[str, Any]:
        """Check artefact ``name`` against its manifest; returns the manifest. Raises
        :class:`CacheCorruptError` naming the first file that does not match, ``FileNotFoundError``
        when the artefact was never built."""
        folder = self.artefact(name)
        try:
            manifest = json.loads((folder / MANIFEST).read_text())
            files = manifest["files"]
        except FileNotFoundError:
            raise FileNotFoundError(f"cache entry {self.path.name} has no {name} artefact") from None
        except (ValueError, KeyError, TypeError) as e:
            raise CacheCorruptError(f"cache entry {self.path.name}: {name}/{MANIFEST} is unreadable ({e})") from None
        for fname, rec in files.items():
            p = folder / fname
            if not p.is_file():
                raise CacheCorruptError(f"cache entry {self.path.name}: {name}/{fname} is missing")
            size = p.stat().st_size
            if size != rec["size"]:
                raise CacheCorruptError(f"cache entry {self.path.name}: {name}/{fname} has {size} bytes "
                                        f"instead of {rec['size']}")
            if _sha256(p) != rec["sha256"]:
                raise CacheCorruptError(f"cache entry {self.path.name}: {name}/{fname} does not match the "
                                        "sha256 its manifest records")
        return manifest

    @contextlib.contextmanager
    def building(self, name: str, **record: Any) -> Iterator[Path]:
        """Build artefact ``name``: yields a new empty folder beside the entry; on a clean exit every file
        in it is recorded in its manifest (with ``record``) and the folder renamed into place (replacing
        an older or damaged one); on an error it is removed and nothing changes."""
        self.path.mkdir(parents=True, exist_ok=True)
        key_file = self.path / "key.json"
        if not key_file.is_file():
            tmp_key = self.path / f".key.{uuid.uuid4().hex[:8]}.tmp"
            tmp_key.write_text(json.dumps(self.key.to_dict(), indent=1, sort_keys=True) + "\n")
            os.replace(tmp_key, key_file)
        tmp = self.path / f".{name}.{uuid.uuid4().hex[:12]}.tmp"
        tmp.mkdir()
        try:
            yield tmp
            files = {p.name: {"size": p.stat().st_size, "sha256": _sha256(p)}
                     for p in sorted(tmp.iterdir()) if p.is_file()}
            manifest = dict(record, files=files, created=time.strftime("%Y-%m-%dT%H:%M:%S"))
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
            final = self.artefact(name)
            if final.exists():  # an older or damaged one: out of the way first (a rename, then removal)
                old = self.path / f".{name}.{uuid.uuid4().hex[:12]}.old"
                os.replace(final, old)
                shutil.rmtree(old, ignore_errors=True)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """An exclusive lock on the entry while it is built (two processes never export it twice)."""
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / f".{self.path.name}.lock", "a+b") as f:
            try:
                import fcntl
            except ImportError:  # pragma: no cover - Windows: no lock, the atomic renames still hold
                yield
                return
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def size_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())

    def artefacts(self) -> List[str]:
        return sorted(p.name for p in self.path.iterdir() if p.is_dir() and (p / MANIFEST).is_file())

    def manifest(self, name: str) -> Dict[str, Any]:
        try:
            return json.loads((self.artefact(name) / MANIFEST).read_text())
        except (OSError, ValueError):
            return {}


def list_entries(root: Optional[Union[str, "os.PathLike[str]"]] = None) -> List[CacheEntry]:
    """Every entry under ``root`` (:func:`cache_root`), by name; unreadable folders are left out."""
    base = cache_root(root)
    if not base.is_dir():
        return []
    out = []
    for p in sorted(base.iterdir()):
        if p.is_dir() and not p.name.startswith(".") and (p / "key.json").is_file():
            try:
                out.append(CacheEntry.open(p))
            except (CacheCorruptError, OSError):
                continue
    return out


def older_formats(root: Path, key: CacheKey) -> List[Path]:
    """The entries under ``root`` of ``key`` in an export format older than ``key.format`` (everything else in
    their ``key.json`` the same): a newer version exports again rather than read them."""
    if not root.is_dir():
        return []
    want = {k: v for k, v in key.to_dict().items() if k != "format"}
    prefix = key.name.rsplit("-", 1)[0] + "-"  # the readable part of the name, which the format leaves alone
    out = []
    for p in sorted(root.glob(prefix + "*")):
        try:
            d = json.loads((p / "key.json").read_text())
        except (OSError, ValueError):
            continue
        if isinstance(d, dict) and int(d.get("format", 0)) < key.format and \
                {k: v for k, v in d.items() if k != "format"} == want:
            out.append(p)
    return out


def clear_entries(names: Optional[List[str]] = None, root: Optional[Union[str, "os.PathLike[str]"]] = None
                  ) -> List[str]:
    """Remove the entries named (folder names, or unique prefixes of them), or every entry when
    ``names`` is empty; returns the names removed. An unknown name raises ``FileNotFoundError``."""
    base = cache_root(root)
    entries = [p.name for p in sorted(base.iterdir()) if p.is_dir() and not p.name.startswith(".")] \
        if base.is_dir() else []
    if names:
        chosen = []
        for n in names:
            hits = [e for e in entries if e == n or e.startswith(n)]
            if len(hits) != 1:
                what = "matches no entry" if not hits else f"matches {len(hits)} entries"
                raise FileNotFoundError(f"cache entry {n!r} {what} in {base} (monsterpp cache list shows them)")
            chosen.append(hits[0])
    else:
        chosen = entries
    for n in chosen:
        old = base / f".{n}.{uuid.uuid4().hex[:8]}.old"
        os.replace(base / n, old)  # gone from the listing at once, even if the removal is slow
        shutil.rmtree(old, ignore_errors=True)
        with contextlib.suppress(OSError):
            (base / f".{n}.lock").unlink()
    return chosen


def file_sha256_cached(path: Union[str, "os.PathLike[str]"], root: Optional[Union[str, "os.PathLike[str]"]] = None
                       ) -> str:
    """The sha256 of a weights file, remembered under the cache by (real path, size, mtime) so that a
    large checkpoint is hashed once, not on every run."""
    path = Path(path)
    st = path.stat()
    real = os.path.realpath(path)
    record = cache_root(root) / ".hashes" / (hashlib.sha1(real.encode("utf-8", "surrogateescape")).hexdigest()
                                             + ".json")
    want = {"path": real, "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    try:
        rec = json.loads(record.read_text())
        if all(rec.get(k) == v for k, v in want.items()) and len(rec.get("sha256", "")) == 64:
            return rec["sha256"]
    except (OSError, ValueError):
        pass
    digest = _sha256(path)
    try:
        record.parent.mkdir(parents=True, exist_ok=True)
        tmp = record.with_name(f".{record.name}.{uuid.uuid4().hex[:8]}.tmp")
        tmp.write_text(json.dumps(dict(want, sha256=digest)) + "\n")
        os.replace(tmp, record)
    except OSError:
        pass  # a read-only cache only costs a re-hash next time
    return digest
