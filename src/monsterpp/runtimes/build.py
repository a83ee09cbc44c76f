"""Building cache entries: export the model to ONNX, convert it to OpenVINO IR, quantise it to int8.

:func:`ensure_artefact` is the one entry point: it returns the entry (:class:`~monsterpp.runtimes.cache.CacheEntry`)
holding the artefact a runtime needs at a precision, building what is missing or damaged first, under
the entry's lock. The first build logs (``monsterpp`` logger) that it is exporting and how long that
took; later calls find everything in place and log nothing.

:func:`weights_id` is the weights' content hash of the cache key: the checkpoint file's sha256 when the
file is known (given, or the one :func:`monsterpp.load_model` read, while no tensor has changed since),
else a hash of the model's state dict (names, dtypes, shapes and bytes). So a model loaded by name in
Python and the command line's ``--weights`` of that name share one entry.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import shutil
import time
import warnings
from typing import Any, Iterator, Optional, Tuple

import torch


from monsterpp.models.factory import loaded_from, state_stamp

from .cache import CacheCorruptError, CacheEntry, CacheKey, cache_root, file_sha256_cached, older_formats
from .sessions import artefact_for, require
from .staged import STAGES_MANIFEST

__all__ = ["weights_id", "state_dict_sha256", "state_stamp", "cache_key", "ensure_artefact", "quiet_exporter"]

log = logging.getLogger("monsterpp")

#: Artefact -> those made from it (removed when it is rebuilt).
_DERIVED = {"onnx": ("openvino", "openvino-int8", "openvino-blobs"), "openvino": ("openvino-int8", "openvino-blobs")}

def state_dict_sha256(model: torch.nn.Module) -> str:
    """sha256 over the model's state dict: every key, dtype, shape and the tensor bytes, in key order."""
    h = hashlib.sha256()
    for key, t in sorted(model.state_dict().items()):
        t = t.detach().cpu().contiguous()
        h.update(f"{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def weights_id(model: torch.nn.Module, weights_file: Optional[str] = None, cache_dir: Optional[str] = None) -> str:
    """The content hash that keys the model's exports (module docstring)."""
    if weights_file is None:
        weights_file = loaded_from(model)
    if weights_file is not None:
        return file_sha256_cached(weights_file, cache_dir)
    return state_dict_sha256(model)


def cache_key(model: torch.nn.Module, weights: str, shape: Optional[Tuple[int, int]], *, iters: Optional[int],
              max_disp: Optional[int], confidence: bool = False, warm_start: bool = False, opset: int = 18,
              staged: bool = False) -> CacheKey:
    """The key of ``model``'s graph for a padded ``shape`` (``None``: dynamic). ``staged``: the stage graphs
    (:mod:`monsterpp.export.staged`), which serve every iteration count (``iters`` is not part of the key)."""
    cfg = model.config
    return CacheKey(weights=weights, variant=str(cfg.variant), encoder=str(cfg.encoder),
                    iters=0 if staged else int(cfg.iters if iters is None else iters), staged=bool(staged),
                    max_disp=int(cfg.max_disp if max_disp is None else max_disp),
                    shape=None if shape is None else (int(shape[0]), int(shape[1])), opset=int(opset),
                    confidence=bool(confidence), warm_start=bool(warm_start))


def _label(model: torch.nn.Module, key: CacheKey) -> str:
    name = "RT-MonSter++" if key.variant == "rt" else "MonSter++"
    return f"{name} ({key.describe()})"


@contextlib.contextmanager
def quiet_exporter(*loggers: str) -> Iterator[None]:
    """The exporter's and NNCF's own chatter (progress, optimisation passes, deprecations) off for a build:
    the ``monsterpp`` lines say what happens."""
    names = loggers or ("torch.onnx", "torch._dynamo", "torch.export", "onnxscript", "onnx_ir", "nncf")
    levels = {n: logging.getLogger(n).level for n in names}
    console = _rich_console()  # NNCF draws its progress bars there, past the logging levels
    quiet = console.quiet if console is not None else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for n in names:
                logging.getLogger(n).setLevel(logging.ERROR)
            if console is not None:
                console.quiet = True
            yield
    finally:
        for n, level in levels.items():
            logging.getLogger(n).setLevel(level)
        if console is not None:
            console.quiet = quiet


def _rich_console() -> Any:
    """rich's global console where rich is installed (NNCF needs it), else ``None``."""
    try:
        import rich
    except ImportError:
        return None
    return rich.get_console()


def _build_onnx(entry: CacheEntry, model: torch.nn.Module) -> None:
    from monsterpp.export.onnx import export_onnx

    key = entry.key
    h, w = key.shape if key.shape is not None else (256, 512)  # the example size of a dynamic graph
    t0 = time.perf_counter()
    log.info("exporting %s to ONNX for the runtime cache (once; later runs reuse it) ...", _label(model, key))
    with entry.building("onnx", exporter="torch.onnx (dynamo)", torch=torch.__version__) as tmp, quiet_exporter():
        with torch.inference_mode(False):
            if key.staged:
                from monsterpp.export.staged import export_stages

                export_stages(model, tmp, h, w, max_disp=key.max_disp, confidence=key.confidence,
                              warm_start=key.warm_start, opset=key.opset)
                return _logged_export(entry, t0)
            export_onnx(model, tmp / "model.onnx", h, w, iters=key.iters, max_disp=key.max_disp,
                        dynamic_shape=key.shape is None, batch_size=key.batch, opset=key.opset,
                        confidence=key.confidence, warm_start=key.warm_start)
    _logged_export(entry, t0)


def _logged_export(entry: CacheEntry, t0: float) -> None:
    log.info("exported in %.1f s into %s", time.perf_counter() - t0, entry.path)


def _build_openvino(entry: CacheEntry) -> None:
    ov = require("openvino", "openvino")
    t0 = time.perf_counter()
    src = entry.artefact("onnx")
    with entry.building("openvino", openvino=ov.__version__) as tmp:
        for graph in sorted(src.glob("*.onnx")):  # model.onnx, or a staged entry's stage graphs
            ov_model = ov.convert_model(str(graph))
            # float32 weights, as exported
            ov.save_model(ov_model, str(tmp / f"{graph.stem}.xml"), compress_to_fp16=False)
        if (src / STAGES_MANIFEST).exists():
            shutil.copyfile(src / STAGES_MANIFEST, tmp / STAGES_MANIFEST)
    log.info("converted to OpenVINO IR in %.1f s", time.perf_counter() - t0)


def _build_int8(entry: CacheEntry, model: torch.nn.Module, pairs: int) -> None:
    from .quantize import quantize_entry
    from .stage_quantize import quantize_stages

    t0 = time.perf_counter()
    log.info("quantising to int8 with NNCF on %d generated pairs (once; later runs reuse it) ...", pairs)
    with quiet_exporter():
        staged = (entry.artefact("openvino") / STAGES_MANIFEST).is_file()
        (quantize_stages if staged else quantize_entry)(entry, pairs)
    log.info("quantised in %.1f s", time.perf_counter() - t0)


def _replace_older_formats(entry: CacheEntry) -> None:
    """Remove the entries of the same key in an older export format, which this version does not read, saying
    so in one line each (the export that follows makes the new one)."""
    for old in older_formats(entry.root, entry.key):
        log.info("the runtime cache entry %s is of an older export format; exporting it again (once)", old.name)
        shutil.rmtree(old, ignore_errors=True)


def ensure_artefact(model: torch.nn.Module, key: CacheKey, runtime: str, precision: str = "fp32",
                    cache_dir: Optional[str] = None, calibration_pairs: int = 12) -> CacheEntry:
    """The entry of ``key`` with the artefact ``runtime`` runs at ``precision`` (and those it is built
    from) present and matching their manifests; builds or rebuilds what is not."""
    entry = CacheEntry(cache_root(cache_dir), key)
    if not entry.path.exists():
        _replace_older_formats(entry)
    needed = ["onnx"]
    if runtime == "openvino":
        needed.append("openvino")
        if precision == "int8":
            needed.append("openvino-int8")
    with entry.lock():
        if "openvino-int8" in needed and not entry.has("openvino-int8"):
            require("nncf", "openvino (`precision` int8)")  # said before any export, not after it
        for name in needed:
            if entry.has(name):
                try:
                    entry.verify(name)
                    continue
                except CacheCorruptError as e:
                    log.warning("%s; rebuilding it", e)
            if name == "onnx":
                _build_onnx(entry, model)
            elif name == "openvino":
                _build_openvino(entry)
            else:
                _build_int8(entry, model, calibration_pairs)
            for derived in _DERIVED.get(name, ()):  # built from what was just rebuilt: stale now
                shutil.rmtree(entry.artefact(derived), ignore_errors=True)
    assert artefact_for(runtime, precision) in needed
    return entry
