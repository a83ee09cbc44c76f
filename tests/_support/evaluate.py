"""Fake stereo predictors for the evaluation harness, and running ``monsterpp evaluate`` with one."""

from __future__ import annotations

import numpy as np

from monsterpp.cli import main
from monsterpp.methods import STEREO_METHODS


class Oracle:
    """Returns the GT of the pair (looked up by the left image), plus ``noise(gt) -> pred``."""

    def __init__(self, ds, noise=lambda g: g):
        self.table = {ds[i]["left"].tobytes(): ds[i]["disp"] for i in range(len(ds))}
        self.noise = noise

    def __call__(self, left, right):
        return self.noise(self.table[left.tobytes()].astype(np.float32))


def _run(capsys, predictor, argv):
    STEREO_METHODS.register("fake", lambda opts: predictor)
    try:
        rc = main(["evaluate", "--method", "fake", "--no-progress"] + argv)
    finally:
        STEREO_METHODS.unregister("fake")
    return rc, capsys.readouterr().out
