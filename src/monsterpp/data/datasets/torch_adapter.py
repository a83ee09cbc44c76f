"""A ``torch.utils.data.Dataset`` view of any stereo dataset or mixture."""

from __future__ import annotations

from typing import Any, Callable, Dict, Optional

import numpy as np
import torch
from torch.utils.data import Dataset

from .base import Sample

__all__ = ["TorchStereoDataset"]


class TorchStereoDataset(Dataset):
    """Wraps a dataset of numpy samples; returns tensors for training code.

    ``transform(sample) -> sample`` runs on the numpy sample first (the hook for
    augmentation: crops, colour jitter, ...). Output::

        left, right : float32 (3, H, W), RGB in [0, 255]
        disp        : float32 (1, H, W)   (absent without GT)
        valid       : float32 (H, W), 1 = GT pixel
        nocc, occ   : float32 (H, W) where the dataset has them
        name        : str; index : int
    """

    def __init__(self, dataset: Any, transform: Optional[Callable[[Sample], Sample]] = None) -> None:
        self.dataset, self.transform = dataset, transform

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> Dict[str, Any]:
        s = self.dataset[index]
        if self.transform is not None:
            s = self.transform(s)
        out: Dict[str, Any] = {
            "left": torch.from_numpy(np.ascontiguousarray(s["left"].transpose(2, 0, 1), dtype=np.float32)),
            "right": torch.from_numpy(np.ascontiguousarray(s["right"].transpose(2, 0, 1), dtype=np.float32)),
            "name": str(s.get("meta", {}).get("name", index)),
            "index": index,
        }
        if "disp" in s:
            out["disp"] = torch.from_numpy(np.ascontiguousarray(s["disp"], dtype=np.float32))[None]
            out["valid"] = torch.from_numpy(np.ascontiguousarray(s["valid"], dtype=np.float32))
        for k in ("nocc", "occ"):
            if k in s:
                out[k] = torch.from_numpy(np.ascontiguousarray(s[k], dtype=np.float32))
        return out
