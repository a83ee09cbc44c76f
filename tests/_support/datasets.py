"""Checks shared by the dataset tests: samples by name, and a dataset against its known GT."""

from __future__ import annotations

import numpy as np


def _by_name(ds):
    return {ds[i]["meta"]["name"]: ds[i] for i in range(len(ds))}


def _check(ds, truth, atol=1e-3):
    got = _by_name(ds)
    assert set(got) == set(truth)
    for name, t in truth.items():
        s = got[name]
        assert s["left"].dtype == np.uint8 and s["left"].shape[2] == 3 and s["right"].shape == s["left"].shape
        assert s["disp"].dtype == np.float32 and s["valid"].dtype == bool
        np.testing.assert_array_equal(s["valid"], t["valid"], err_msg=name)
        np.testing.assert_allclose(s["disp"][t["valid"]], np.asarray(t["disp"])[t["valid"]], atol=atol, err_msg=name)
        for k in ("nocc", "occ", "obj_map"):
            if k in t:
                np.testing.assert_array_equal(s[k], t[k], err_msg=f"{name} {k}")
