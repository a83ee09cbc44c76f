"""Weights files by name: the releases' catalogue, the hub (download, cache, verify), the embedded default.

Imports: io, core, version.

The embedded default, ``monsterpp_tiny.safetensors``, lives in this folder (package data).
:mod:`monsterpp.weights.catalogue` holds the names and what each file is; :mod:`monsterpp.weights.hub`
says how names are resolved, cached and verified.
"""

from .hub import (DEFAULT_WEIGHTS_ENV, STATE_ENV, cached_path, download, embedded_path, hub_cache_dir,
                  hub_endpoint, is_offline, local_status, resolve_weights)

__all__ = ["DEFAULT_WEIGHTS_ENV", "STATE_ENV", "cached_path", "download", "embedded_path", "hub_cache_dir",
           "hub_endpoint", "is_offline", "local_status", "resolve_weights"]
