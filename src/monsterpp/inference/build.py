"""A predictor from names: the one path from a command's options or a node's parameters to a bound
:class:`~monsterpp.inference.predictor.Predictor` (:func:`open_predictor`).

The runtime's own checks (precision, device, dynamic shape) run before any weights are resolved, so a
wrong option is one line, not a download followed by an error; then the weights file is resolved (a file
or a registered name), the runtime made (a missing package is said here, before any model is loaded), the
model loaded on the runtime's device (the CPU for a graph runtime) and bound.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable, Optional

from monsterpp.core.errors import CheckpointError, InputError

__all__ = ["RuntimeOptions", "open_runtime", "open_predictor"]


@dataclass(frozen=True)
class RuntimeOptions:
    """What runs the network: ``runtime`` (a name of :data:`monsterpp.runtimes.RUNTIMES`), ``device``
    (``"auto"``: a GPU where eager PyTorch sees one, the CPU for a graph runtime), ``precision``, CPU
    ``threads`` (``None``: every core) and, for a graph runtime, ``dynamic_shape`` (one graph for every size)."""

    runtime: str = "torch"
    device: Optional[str] = "auto"
    precision: str = "fp32"
    threads: Optional[int] = None
    dynamic_shape: bool = False

    def check(self) -> Any:
        """The runtime's class, after its checks of these options (one line each; whether its package is
        installed is :func:`open_runtime`'s)."""
        from monsterpp.runtimes import RUNTIMES

        cls = RUNTIMES.get(self.runtime)
        cls.check_precision(self.precision)
        cls.device_for(self.device)
        if self.dynamic_shape and not cls.exported:
            graphs = " or ".join(n for n in RUNTIMES.names() if RUNTIMES.get(n).exported)
            raise InputError(f"`dynamic_shape` applies to `runtime` {graphs}")
        return cls


def open_runtime(options: RuntimeOptions = RuntimeOptions(), weights_file: Optional[str] = None,
                 env: Any = None) -> Any:
    """``(runtime object, device)`` of ``options`` (checked first): a graph runtime's cache is keyed by
    ``weights_file``'s sha256; ``env`` (a :class:`~monsterpp.core.distributed.ShardEnv`): the device of this
    rank of a sharded run."""
    from monsterpp.core.device import resolve_device
    from monsterpp.runtimes import make_runtime

    cls = options.check()
    if cls.exported:
        cls.check_available()
    device = resolve_device(cls.device_for(options.device), env)
    kwargs: dict = {"threads": options.threads}
    if cls.exported:
        kwargs.update(weights_file=weights_file, dynamic_shape=options.dynamic_shape)
    return make_runtime(cls.name, **kwargs), device


def _default_loader(path: str, **kw: Any) -> Any:
    from monsterpp.models.factory import load_model

    return load_model(path, **kw)


def open_predictor(weights: Any = "default", options: RuntimeOptions = RuntimeOptions(), *,
                   iters: Optional[int] = None, max_disp: Optional[int] = None, strip_rows: Optional[int] = None,
                   load_model: Optional[Callable[..., Any]] = None, env: Any = None) -> Any:
    """A :class:`~monsterpp.inference.predictor.Predictor` of ``weights`` (a checkpoint file or a registered
    name; module docstring) on ``options``' runtime. ``iters``, ``max_disp``, ``strip_rows``: the
    predictor's defaults; ``load_model(path, device=, max_disp=)``: the checkpoint loader (default
    :func:`monsterpp.load_model`); ``env``: this rank of a sharded run. A checkpoint that does not fit
    raises :class:`~monsterpp.core.errors.CheckpointError` naming the file."""
    from monsterpp.inference.predictor import Predictor
    from monsterpp.weights import resolve_weights

    options.check()
    path = str(resolve_weights(os.fspath(weights), kind="stereo"))
    runtime, device = open_runtime(options, path, env)
    try:
        model = (load_model or _default_loader)(path, device=device, max_disp=max_disp)
    except CheckpointError as e:
        if path in str(e):
            raise
        raise CheckpointError(f"checkpoint {path} does not fit: {e}") from e
    return Predictor(model, runtime=runtime, precision=options.precision, iters=iters, max_disp=max_disp,
                     strip_rows=strip_rows)
