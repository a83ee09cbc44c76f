"""Type aliases shared by the whole package."""

from __future__ import annotations

import os
from typing import Union

__all__ = ["PathLike"]

#: A file-system path: ``str`` or any ``os.PathLike`` (``pathlib.Path``).
PathLike = Union[str, "os.PathLike[str]"]
