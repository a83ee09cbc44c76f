"""Paper tables in one command: the zero-shot generalization table and the DrivingStereo weather table.

``monsterpp evaluate --suite zero-shot --roots roots.yaml --weights W`` runs every benchmark of the
paper's generalization table (Tab. "Zero-shot generalization benchmark") whose root is given and
exists, each with the protocol the official repository validates it with (``evaluate_stereo.py``,
``--protocol monster`` of :func:`~monsterpp.eval.evaluate.evaluate`):

=============  ==========================  ===========================================================
column         benchmark / split           protocol
=============  ==========================  ===========================================================
KITTI-12       KITTI 2012 training (194)   ``disp_noc``, \\|d\\| < 192, >3 px pooled
KITTI-15       KITTI 2015 training (200)   ``disp_noc_0``, \\|d\\| < 192, >3 px pooled
ETH3D          two-view training (27)      non-occluded, >1 px, mean over images
Middlebury     MiddEval3 trainingH (15)    non-occluded, \\|d\\| < 192, >2 px, mean over images
=============  ==========================  ===========================================================

``--suite drivingstereo`` runs the four weather subsets (half resolution, the official
``DrivingStereo`` class's default) with ``validate_driving``'s rule and reports >3 px over all GT
pixels (Tab. "Zero-shot generalization performance on DrivingStereo", columns Sunny, Cloudy,
Rainy, Foggy, Avg.).

The roots file is YAML (needs PyYAML, in the ``eval`` extra) or JSON, a mapping from a benchmark key
to its folder: ``kitti2012``, ``kitti2015``, ``eth3d``, ``middlebury`` (the MiddEval3 folder or the
one above it) and ``drivingstereo`` (the folder holding ``sunny/``, ``cloudy/``...). A missing key
or folder skips that column with a note; ``Avg.`` is the mean of the columns that ran (the paper
averages all of them, so it is marked when some are missing).
"""

from __future__ import annotations

import math
import os
from typing import Any, Dict, List, Mapping, Optional, Tuple

from monsterpp.data.datasets.base import DatasetLayoutError

from monsterpp.core.registry import Registry

from .evaluate import StereoFn, evaluate

__all__ = ["SUITES", "read_roots", "run_suite", "format_suite"]

# (column, benchmark, roots key, split, protocol, metric)
Column = Tuple[str, str, str, Optional[str], str, str]
_SUITE_TABLE: Dict[str, Dict[str, Any]] = {
    "zero-shot": {
        "title": "Zero-shot generalization (paper Tab. zero-all layout)",
        "columns": [("KITTI-12 (>3px)", "kitti2012", "kitti2012", "training", "monster", "bad3"),
                    ("KITTI-15 (>3px)", "kitti2015", "kitti2015", "training", "monster", "bad3"),
                    ("ETH3D (>1px)", "eth3d", "eth3d", "training", "monster", "bad1"),
                    ("Middlebury (>2px)", "middlebury", "middlebury", "trainingH", "monster", "bad2")],
    },
    "drivingstereo": {
        "title": "DrivingStereo zero-shot, >3px All (paper Tab. zero_driving layout)",
        "columns": [(w.capitalize(), "drivingstereo", "drivingstereo", w, "official", "bad3")
                    for w in ("sunny", "cloudy", "rainy", "foggy")],
    },
}


#: The paper tables ``run_suite`` reproduces, by name.
SUITES: Registry[Dict[str, Any]] = Registry("suite")
for _name, _suite in _SUITE_TABLE.items():
    SUITES.register(_name, _suite)


def read_roots(path: str) -> Dict[str, str]:
    """The ``{benchmark key: folder}`` mapping of a YAML or JSON file (relative folders are taken
    relative to the file)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"roots file not found: {path}")
    with open(path, "r", encoding="utf-8") as f:
        text = f.read()
    data: Any
    if path.endswith(".json"):
        import json
        try:
            data = json.loads(text)
        except ValueError as e:
            raise ValueError(f"roots file {path} is not valid JSON: {e}") from None
    else:
        try:
            import yaml
        except ImportError:
            raise ValueError(f"reading {path} needs PyYAML (pip install 'monsterpp[eval]'), or give a .json file") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ValueError(f"roots file {path} is not valid YAML: {' '.join(str(e).split())}") from None
    if not isinstance(data, Mapping) or not all(isinstance(v, str) for v in data.values()):
        raise ValueError(f"roots file {path} must map benchmark names to folders, e.g. 'kitti2015: /data/kitti/2015'")
    base = os.path.dirname(os.path.abspath(path))
    return {str(k): v if os.path.isabs(v) else os.path.join(base, v) for k, v in data.items()}


def run_suite(predictor: StereoFn, suite: str, roots: Mapping[str, str], max_samples: Optional[int] = None,
              progress: bool = True) -> Dict[str, Any]:
    """Run every column of ``suite`` whose root exists. Returns ``{"suite", "title", "columns":
    [{"column", "benchmark", "split", "protocol", "metric", "value" | None, "note"?, "result"?}],
    "avg", "avg_over"}``."""
    spec = SUITES.get(suite)
    cols: List[Dict[str, Any]] = []
    for label, bench, key, split, proto, metric in spec["columns"]:
        col: Dict[str, Any] = {"column": label, "benchmark": bench, "split": split, "protocol": proto,
                               "metric": metric, "value": None}
        root = roots.get(key)
        if not root:
            col["note"] = f"skipped: no '{key}' entry in the roots file"
        elif not os.path.isdir(root):
            col["note"] = f"skipped: {root} does not exist"
        else:
            try:
                res = evaluate(predictor, bench, root, split=split, protocol=proto, max_samples=max_samples,
                               progress=progress)
            except DatasetLayoutError as e:
                col["note"] = f"skipped: {str(e).splitlines()[0]}"
            else:
                res.pop("per_image", None)
                col["result"] = res
                col["value"] = res["metrics"].get(metric)
        cols.append(col)
    done = [c["value"] for c in cols if c["value"] is not None and math.isfinite(c["value"])]
    return {"suite": suite, "title": spec["title"], "columns": cols,
            "avg": sum(done) / len(done) if done else None, "avg_over": len(done)}


def format_suite(result: Mapping[str, Any], method: str = "method") -> str:
    """One row per method in the paper's layout (values in percent, two decimals), then the notes."""
    cols = result["columns"]
    heads = [c["column"] for c in cols] + ["Avg."]
    n = len(cols)
    vals = [("-" if c["value"] is None else f"{c['value']:.2f}") for c in cols]
    avg = result["avg"]
    vals.append("-" if avg is None else f"{avg:.2f}" + ("" if result["avg_over"] == n else f" ({result['avg_over']}/{n})"))
    wm = max(len(method), len("Method"))
    widths = [max(len(h), len(v)) for h, v in zip(heads, vals)]
    line = lambda first, cells: " | ".join([f"{first:<{wm}}"] + [f"{c:>{w}}" for c, w in zip(cells, widths)])
    out = [result["title"], line("Method", heads), "-+-".join(["-" * wm] + ["-" * w for w in widths]), line(method, vals)]
    for c in cols:
        if c.get("note"):
            out.append(f"note: {c['column']}: {c['note']}")
    if result["avg_over"] not in (0, n):
        out.append(f"note: Avg. is over the {result['avg_over']} columns that ran (the paper averages all {n})")
    return "\n".join(out)
