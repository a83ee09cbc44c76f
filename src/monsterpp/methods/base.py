"""The method base class: what a method declares about itself."""

from __future__ import annotations

from typing import Any, ClassVar, Dict

__all__ = ["Method", "construct_plugin"]


class Method:
    """Base of the package's methods; plug-ins may derive from it or be plain callables.

    Capabilities are declared, never probed: the harnesses read these attributes (a plain function
    gets the defaults).

    * ``task``: ``"stereo"`` or ``"mvs"``, the call contract it follows (:mod:`monsterpp.methods`).
    * ``supports_confidence``: a multi-view predictor returns a real confidence (otherwise all ones).
    * ``uses_ndisp``: a stereo predictor takes the sample's calibrated search range as ``ndisp=``.
    * ``multiple``: a multi-view predictor needs H and W to be multiples of this.
    """

    task: ClassVar[str] = "stereo"
    supports_confidence: ClassVar[bool] = False
    uses_ndisp: ClassVar[bool] = False
    multiple: ClassVar[int] = 1

    @classmethod
    def from_options(cls, options: Dict[str, Any]) -> "Method":
        """Build from the options dict of :func:`monsterpp.methods.load_method`."""
        raise NotImplementedError

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError


def construct_plugin(obj: Any, options: Dict[str, Any]) -> Any:
    """A plug-in ``NAME`` of ``package.module:NAME``: a predictor is used as it is; a class is built with
    the options dict, or with no argument when its constructor takes none."""
    if not isinstance(obj, type):
        return obj
    try:
        return obj(options)
    except TypeError as e:
        # Only an argument-binding failure of the call itself (no frame below this one) means "takes no
        # options"; a TypeError raised inside the constructor is the plug-in's own and propagates.
        if e.__traceback__ is not None and e.__traceback__.tb_next is None:
            return obj()
        raise
