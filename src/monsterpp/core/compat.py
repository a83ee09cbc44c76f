"""The import paths of the modules that moved into their layer's folder, kept working for one release.

``import monsterpp`` installs :class:`MovedModules` on :data:`sys.meta_path`: importing an old path (``from
monsterpp.data.formats import read_image``) warns once with a :class:`DeprecationWarning` that names the new
path, and gives the module at the new path (the same object, so ``isinstance`` and monkeypatching agree).
An old module whose contents went to several new ones is a module that looks its names up in them, in order.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings
from typing import Any, Dict, Optional, Sequence, Tuple

__all__ = ["MOVED", "MovedModules", "install", "moved_warning"]

#: Old module path -> the new modules that hold its names (the first is the one the warning names).
MOVED: Dict[str, Tuple[str, ...]] = {
    "monsterpp.errors": ("monsterpp.core.errors",),
    "monsterpp.types": ("monsterpp.core.types",),
    "monsterpp.registry": ("monsterpp.core.registry",),
    "monsterpp.precision": ("monsterpp.core.precision",),
    "monsterpp.device": ("monsterpp.core.device",),
    "monsterpp.config": ("monsterpp.core.config",),
    "monsterpp.viz": ("monsterpp.io.viz",),
    "monsterpp.data.formats": ("monsterpp.io.formats",),
    "monsterpp.data.encodings": ("monsterpp.io.encodings",),
    "monsterpp.data.exr": ("monsterpp.io.exr",),
    "monsterpp.data.pointclouds": ("monsterpp.io.pointclouds",),
    "monsterpp.data.video": ("monsterpp.io.video",),
    "monsterpp.data.calib": ("monsterpp.io.calib",),
    "monsterpp.data.calib_opencv": ("monsterpp.io.calib_opencv",),
    "monsterpp.data.stereo_calibration": ("monsterpp.io.stereo_calibration",),
    "monsterpp.data.inputs": ("monsterpp.io.inputs",),
    "monsterpp.data.bags": ("monsterpp.io.ros.bags",),
    "monsterpp.data.bag_writer": ("monsterpp.io.ros.bag_writer",),
    "monsterpp.data.ros_messages": ("monsterpp.io.ros.messages",),
    "monsterpp.checkpoints": ("monsterpp.models.checkpoints",),
    "monsterpp.predictor": ("monsterpp.inference.predictor",),
    "monsterpp.pipeline": ("monsterpp.inference.steps",),
    "monsterpp.tiling": ("monsterpp.inference.tiling", "monsterpp.models.memory"),
    "monsterpp.results": ("monsterpp.inference.results",),
    "monsterpp.hostmem": ("monsterpp.inference.hostmem",),
    "monsterpp.shards": ("monsterpp.jobs.shards", "monsterpp.core.distributed", "monsterpp.core.device"),
    "monsterpp.bags": ("monsterpp.jobs.bags",),
    "monsterpp.pairs": ("monsterpp.jobs.pairs",),
    "monsterpp.video": ("monsterpp.jobs.video", "monsterpp.io.video", "monsterpp.stream.sinks"),
    "monsterpp.eval.sharded": ("monsterpp.jobs.evaluate",),
    "monsterpp.demo": ("monsterpp.app.demo",),
}


def moved_warning(old: str, new: str, stacklevel: int = 3) -> None:
    """The one warning of an old import path (``old``), naming its new one."""
    warnings.warn(f"{old} moved to {new}; import it from there (the old path goes in the next release)",
                  DeprecationWarning, stacklevel=stacklevel)


class _Forwarding(types.ModuleType):
    """An old module whose names now live in several modules: each attribute from the first that has it."""

    def __init__(self, name: str, targets: Sequence[str]) -> None:
        super().__init__(name, f"moved: {', '.join(targets)}")
        self._targets = tuple(targets)

    def __getattr__(self, attr: str) -> Any:
        for target in self._targets:
            module = importlib.import_module(target)
            if hasattr(module, attr):
                return getattr(module, attr)
        raise AttributeError(f"module {self.__name__!r} (moved to {', '.join(self._targets)}) has no attribute "
                             f"{attr!r}")


class MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """The finder and loader of the old paths in :data:`MOVED` (module docstring)."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Optional[Any]:
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: Any) -> types.ModuleType:
        targets = MOVED[spec.name]
        # stacklevel: past importlib's frames, at the caller's import statement
        moved_warning(spec.name, targets[0], stacklevel=8)
        if len(targets) == 1:
            return importlib.import_module(targets[0])
        return _Forwarding(spec.name, targets)

    def exec_module(self, module: types.ModuleType) -> None:
        """Nothing to run: the module is the new one."""


def install() -> None:
    """Put :class:`MovedModules` on :data:`sys.meta_path` (once)."""
    if not any(isinstance(f, MovedModules) for f in sys.meta_path):
        sys.meta_path.append(MovedModules())
