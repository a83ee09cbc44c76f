"""Type aliases shared by the whole package."""

from __future__ import annotations

import os
import sys
from typing import Any, Union

__all__ = ["PathLike", "is_tensor"]

#: A file-system path: ``str`` or any ``os.PathLike`` (``pathlib.Path``).
PathLike = Union[str, "os.PathLike[str]"]


def is_tensor(x: Any) -> bool:
    """Whether ``x`` is a torch tensor, without importing torch (a process that never imported it holds none)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)
