"""MonSter++: stereo matching with monocular depth priors.

Public API::

    model = monsterpp.load_model("default")                    # the embedded model; no network
    model = monsterpp.load_model("Mix_all_large")              # a release by name: downloaded once, cached
    model = monsterpp.load_model("path/to/file.pth")           # official .pth or our .safetensors
    disp = monsterpp.predict(model, left_rgb, right_rgb)        # (H, W) float32 disparity in px
"""

from .version import __version__

from .checkpoints import save_model
from .config import MonsterConfig, monster_config, rt_config
from .errors import CheckpointError, InputError, MonsterError
from .models.factory import convert_checkpoint, create_model, load_model
from .registry import RELEASES, model_config
from .weights import resolve_weights


def __getattr__(name):
    # The inference helpers import numpy/PIL-heavy modules; load them on first use.
    if name in ("predict", "disparity_to_depth", "disparity_to_pointcloud"):
        from . import inference
        return getattr(inference, name)
    raise AttributeError(f"module 'monsterpp' has no attribute {name!r}")


__all__ = [
    "__version__", "CheckpointError", "InputError", "MonsterConfig", "MonsterError", "RELEASES", "convert_checkpoint",
    "create_model", "load_model", "model_config", "monster_config", "predict", "resolve_weights", "rt_config", "save_model",
]
