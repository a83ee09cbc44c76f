"""The evaluation harness: run a predictor over a benchmark split with that benchmark's protocol.

A *predictor* is any callable ``(left, right) -> disp``: uint8 (H, W, 3) RGB
views in, float32 (H, W) left disparity out, ``inf`` where it makes no
estimate (:mod:`monsterpp.methods`: a MonSter++ checkpoint, OpenCV's StereoSGBM,
or a plug-in; tests pass fakes).

Protocols (``protocol=``):

* ``"official"``: the benchmark's own devkit rules (:mod:`monsterpp.eval.metrics`):
  KITTI 2015 D1 bg/fg/all Noc/All pooled, KITTI 2012 Out-x per image,
  Middlebury v3 at full resolution, ETH3D with coverage.
* ``"monster"``: the MonSter++ / IGEV ``evaluate_stereo.py`` validators (benchmarks.md B,
  "Repo evaluators"): KITTI 2015 ``disp_noc_0`` |d|<192 >3 px pooled, Middlebury
  nocc & d<192 >2 px at the split's resolution, ETH3D nocc >1 px per image.
  Those validators assume dense predictions, so ``inf`` holes (SGBM) are filled
  with the KITTI background interpolation first; ``nan`` is kept, so a broken
  image is skipped as ``validate_sceneflow`` does.

SceneFlow has one protocol (the repo's: Things TEST finalpass, D1 = >3 px pooled, EPE per image);
DrivingStereo too (the repo's ``validate_driving``: |d| < 192, >1/2/3 px pooled, EPE per image; the
paper's weather table reports >3 px "All").
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from monsterpp.core.registry import Registry
from monsterpp.data import datasets as dsets
from monsterpp.eval import metrics as M
from monsterpp.io.formats import atomic_write

__all__ = ["StereoFn", "BENCHMARKS", "BENCHMARK_ALIASES", "REGION_PRESETS", "resolve_benchmark", "evaluate",
           "format_table", "write_json", "run_predictor"]

#: A stereo method: ``(left, right) -> disparity`` (:mod:`monsterpp.methods`).
StereoFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ----------------------------------------------------------------------------- protocols
def _dense(pred: np.ndarray) -> np.ndarray:
    holes = np.isinf(pred)
    return M.kitti_interpolate_background(np.where(holes, 0.0, pred), ~holes) if holes.any() else pred


def _gt_inf(s: Dict[str, Any]) -> np.ndarray:
    return np.where(s["valid"], s["disp"], np.inf)


class _Scorer:
    """Adapts one accumulator to samples; ``score(pred, sample)``, ``result()``."""

    def __init__(self, acc: Any, fn: Callable[[Any, np.ndarray, Dict[str, Any]], None]) -> None:
        self.acc, self.fn = acc, fn

    def score(self, pred: np.ndarray, s: Dict[str, Any]) -> None:
        self.fn(self.acc, pred, s)

    def result(self) -> Dict[str, float]:
        return self.acc.result()


def _mask(s: Dict[str, Any], key: str) -> np.ndarray:
    if key not in s:
        raise ValueError(f"{s['meta']['name']}: this protocol needs the '{key}' mask, which the dataset lacks")
    return s[key]


def _midd_official(acc: M.MiddleburyAccumulator, pred: np.ndarray, s: Dict[str, Any]) -> None:
    calib = s["meta"].get("calib")
    acc.update(pred, _gt_inf(s), s.get("nocc"), maxdisp=calib.ndisp if calib else None,
               rounddisp=bool(calib.isint) if calib else False, name=s["meta"]["name"])


#: Accumulator whose thresholds and pooling a benchmark's region rows use (its repo-validator preset).
REGION_PRESETS: Dict[str, Callable[[], M.StereoAccumulator]] = {
    "sceneflow": M.StereoAccumulator.sceneflow, "kitti2015": M.StereoAccumulator.kitti,
    "kitti2012": M.StereoAccumulator.kitti, "middlebury": M.StereoAccumulator.middlebury,
    "middlebury2014": M.StereoAccumulator.middlebury, "eth3d": M.StereoAccumulator.eth3d,
    "drivingstereo": M.StereoAccumulator.drivingstereo,
}


@dataclass
class Benchmark:
    """How to load a benchmark split and score it under each protocol."""

    dataset: Callable[[str, Optional[str], str], Any]          # (root, split, protocol) -> dataset
    scorers: Dict[str, Callable[[], _Scorer]]
    default_split: str
    table: Dict[str, List[str]]                                 # protocol -> keys to print
    submission: Optional[str] = None                            # submission writer name


def _kitti_ds(cls: Any) -> Callable[[str, Optional[str], str], Any]:
    return lambda root, split, proto: cls(root, split or "training", gt="noc" if proto == "monster" else "occ")


def _midd_ds(root: str, split: Optional[str], proto: str) -> Any:
    res = (split or "H")[-1]
    part = "test" if (split or "").startswith("test") else "training"
    gt_res = "F" if proto == "official" and part == "training" else "same"
    return dsets.MiddEval3(root, part, res, gt_resolution=gt_res)


_MIDD_KEYS = [f"{m}-{r}" for r in ("nonocc", "all") for m in ("bad0.5", "bad1", "bad2", "bad4", "invalid", "avgerr", "rms")]
_ETH_KEYS = [f"{m}-{r}" for r in ("nocc", "all") for m in ("bad0.5", "bad1", "bad2", "bad4", "avgerr", "rms", "A90", "coverage")]

_BENCHMARK_TABLE: Dict[str, Benchmark] = {
    "sceneflow": Benchmark(
        lambda root, split, proto: dsets.SceneFlow(root, "TEST", "finalpass", subset="raft400" if split == "raft400" else None),
        {"official": lambda: _Scorer(M.StereoAccumulator.sceneflow(), lambda a, p, s: a.update(p, s["disp"], s["valid"], s["meta"]["name"]))},
        "TEST", {"official": ["epe", "bad1", "bad3", "n_images", "n_skipped"]}),
    "kitti2015": Benchmark(
        _kitti_ds(dsets.KITTI2015),
        {"official": lambda: _Scorer(M.Kitti2015Accumulator(), lambda a, p, s: a.update(
            p, s["disp"], s["valid"], s.get("nocc"), s.get("obj_map"), s["meta"]["name"])),
         "monster": lambda: _Scorer(M.StereoAccumulator.kitti(), lambda a, p, s: a.update(
             _dense(p), s["disp"], s["valid"], s["meta"]["name"]))},
        "training", {"official": [f"D1-{r}-{t}" for t in ("Noc", "All") for r in ("bg", "fg", "all")] + ["EPE-Noc", "EPE-All", "density"],
                     "monster": ["epe", "bad3", "n_images"]}, "kitti"),
    "kitti2012": Benchmark(
        _kitti_ds(dsets.KITTI2012),
        {"official": lambda: _Scorer(M.Kitti2012Accumulator(), lambda a, p, s: a.update(
            p, s["disp"], s["valid"], s.get("nocc"), s["meta"]["name"])),
         "monster": lambda: _Scorer(M.StereoAccumulator.kitti(), lambda a, p, s: a.update(
             _dense(p), s["disp"], s["valid"], s["meta"]["name"]))},
        "training", {"official": [f"Out-{x}-{t}" for t in ("Noc", "All") for x in (2, 3, 4, 5)] + ["Avg-Noc", "Avg-All", "density"],
                     "monster": ["epe", "bad3", "n_images"]}, "kitti"),
    "middlebury": Benchmark(
        _midd_ds,
        {"official": lambda: _Scorer(M.MiddleburyAccumulator(), _midd_official),
         "monster": lambda: _Scorer(M.StereoAccumulator.middlebury(), lambda a, p, s: a.update(
             _dense(p), s["disp"], s["valid"] & _mask(s, "nocc"), s["meta"]["name"]))},
        "trainingH", {"official": _MIDD_KEYS, "monster": ["epe", "bad2", "n_images"]}, "middlebury"),
    "middlebury2014": Benchmark(
        lambda root, split, proto: dsets.Middlebury2014(root),
        {"official": lambda: _Scorer(M.MiddleburyAccumulator(), _midd_official),
         "monster": lambda: _Scorer(M.StereoAccumulator.middlebury(), lambda a, p, s: a.update(
             _dense(p), s["disp"], s["valid"] & s.get("nocc", s["valid"]), s["meta"]["name"]))},
        "all", {"official": _MIDD_KEYS, "monster": ["epe", "bad2", "n_images"]}),
    "drivingstereo": Benchmark(
        lambda root, split, proto: dsets.DrivingStereo(root, split or "sunny"),
        {"official": lambda: _Scorer(M.StereoAccumulator.drivingstereo(), lambda a, p, s: a.update(
            _dense(p), s["disp"], s["valid"], s["meta"]["name"]))},
        "sunny", {"official": ["bad3", "bad2", "bad1", "epe", "n_images"]}),
    "eth3d": Benchmark(
        lambda root, split, proto: dsets.ETH3D(root, split or "training"),
        {"official": lambda: _Scorer(M.ETH3DAccumulator(), lambda a, p, s: a.update(
            p, _gt_inf(s), s.get("nocc"), s["meta"]["name"])),
         "monster": lambda: _Scorer(M.StereoAccumulator.eth3d(), lambda a, p, s: a.update(
             _dense(p), s["disp"], s["valid"] & _mask(s, "nocc"), s["meta"]["name"]))},
        "training", {"official": _ETH_KEYS, "monster": ["epe", "bad1", "n_images"]}, "eth3d"),
}


#: Short names people type for the benchmarks (matched ignoring case, '-', '_' and spaces).
BENCHMARK_ALIASES: Dict[str, str] = {
    "kitti15": "kitti2015", "kitti2015": "kitti2015",
    "kitti12": "kitti2012", "kitti2012": "kitti2012",
    "mb": "middlebury", "midd": "middlebury", "middlebury": "middlebury", "middeval3": "middlebury",
    "mbv3": "middlebury", "middleburyv3": "middlebury", "mb3": "middlebury",
    "mb2014": "middlebury2014", "mb14": "middlebury2014", "middlebury2014": "middlebury2014",
    "midd2014": "middlebury2014",
    "eth3d": "eth3d", "eth": "eth3d",
    "sf": "sceneflow", "sceneflow": "sceneflow", "things": "sceneflow", "flyingthings": "sceneflow",
    "flyingthings3d": "sceneflow",
}




def _benchmark_key(name: str) -> str:
    return "".join(c for c in name.lower() if c not in "-_ ")


#: The stereo benchmarks (:class:`Benchmark`), by name and short alias (case, '-', '_' and spaces ignored).
BENCHMARKS: Registry[Benchmark] = Registry("benchmark", normalize=_benchmark_key)
for _name, _bench in _BENCHMARK_TABLE.items():
    BENCHMARKS.register(_name, _bench, aliases=tuple(a for a, t in BENCHMARK_ALIASES.items() if t == _name and a != _name))


def resolve_benchmark(name: str) -> str:
    """The benchmark key of ``BENCHMARKS`` for a name or short alias (``kitti15``, ``mb2014``, ``sf``, ...)."""
    if name in BENCHMARKS:
        return BENCHMARKS.key(name)
    short = sorted(k for k in BENCHMARK_ALIASES if k not in _BENCHMARK_TABLE)
    raise BENCHMARKS.unknown(name, f" (short names: {', '.join(short)})")


# ----------------------------------------------------------------------------- harness
def run_predictor(predictor: StereoFn, s: Dict[str, Any]) -> "tuple[np.ndarray, float]":
    """``(disparity, seconds)`` of ``predictor`` on sample ``s`` (its ``ndisp`` too when it ``uses_ndisp``)."""
    t0 = time.perf_counter()
    if getattr(predictor, "uses_ndisp", False):
        ndisp = getattr(s["meta"].get("calib"), "ndisp", None)
        pred = np.asarray(predictor(s["left"], s["right"], ndisp=ndisp), dtype=np.float32)
    else:
        pred = np.asarray(predictor(s["left"], s["right"]), dtype=np.float32)
    dt = time.perf_counter() - t0
    if pred.shape != s["left"].shape[:2]:
        raise ValueError(f"predictor returned {pred.shape} for {s['meta']['left']}, "
                         f"expected (H, W) = {s['left'].shape[:2]}")
    return pred, dt


def evaluate(predictor: StereoFn, benchmark: str, root: str, split: Optional[str] = None,
             protocol: str = "official", max_samples: Optional[int] = None, progress: bool = True,
             submission_dir: Optional[str] = None, regions: Sequence[str] = (),
             distance_split: float = 20.0,
             predictions: Optional[Callable[[int, Dict[str, Any]], "tuple[np.ndarray, float]"]] = None
             ) -> Dict[str, Any]:
    """Run ``predictor`` over a benchmark split and score it.

    Returns ``{"benchmark", "protocol", "split", "root", "n_samples", "metrics", "runtime_s",
    "per_image": [{"name", "runtime_s"}...]}``. Splits without GT (test sets) are only
    predicted; give ``submission_dir`` to write the benchmark's submission files.
    ``regions`` (kinds of :mod:`monsterpp.eval.regions`: ``edges``, ``occlusion``, ``distance``)
    adds ``"regions": {name: metrics}`` scored with the benchmark's validator thresholds (all GT
    pixels of the region), and ``"regions_missing"`` for kinds the dataset cannot give.
    ``predictions(i, sample) -> (disparity, seconds)`` replaces running ``predictor`` (a sharded run's
    stored results, :mod:`monsterpp.jobs.evaluate`).
    """
    benchmark = resolve_benchmark(benchmark)
    bm = BENCHMARKS[benchmark]
    if protocol not in bm.scorers:
        raise ValueError(f"{benchmark} has protocols {', '.join(bm.scorers)}, not {protocol!r}")
    ds = bm.dataset(root, split, protocol)
    scorer = bm.scorers[protocol]()
    from monsterpp.eval.regions import RegionAccumulator
    region_acc = RegionAccumulator(regions, REGION_PRESETS[benchmark], distance_split) if regions else None
    writer = None
    if submission_dir is not None:
        from monsterpp.eval.submission import submission_writer

        res = getattr(ds, "resolution", "H")
        writer = submission_writer(bm.submission or benchmark, submission_dir,
                                   split="test" if (split or "").startswith("test") else "training", resolution=res)
        if writer is None:
            raise ValueError(f"{benchmark} has no submission format")
    n = len(ds) if max_samples is None else min(len(ds), max_samples)
    from tqdm import tqdm

    per_image: List[Dict[str, Any]] = []
    scored = 0
    for i in tqdm(range(n), desc=f"{benchmark}/{protocol}", unit="pair", disable=not progress):
        s = ds[i]
        pred, dt = run_predictor(predictor, s) if predictions is None else predictions(i, s)
        if "disp" in s:
            scorer.score(pred, s)
            scored += 1
            if region_acc is not None:
                region_acc.update(pred, s)
        if writer is not None:
            writer(s["meta"]["name"], pred, dt)
        per_image.append({"name": s["meta"]["name"], "runtime_s": dt})
    metrics = scorer.result() if scored else {}
    out = {"benchmark": benchmark, "protocol": protocol, "split": split or bm.default_split,
           "root": os.path.abspath(root), "n_samples": n, "metrics": metrics,
           "runtime_s": float(np.mean([p["runtime_s"] for p in per_image])) if per_image else float("nan"),
           "table": bm.table[protocol], "per_image": per_image}
    if region_acc is not None:
        out["regions"] = region_acc.result()
        out["regions_missing"] = region_acc.missing()
    return out


def format_table(result: Dict[str, Any]) -> str:
    """A two-column text table of the headline metrics, the regions' and the mean run time per pair."""
    m = result["metrics"]
    keys = [k for k in result.get("table", m) if k in m] or list(m)
    title = f"{result['benchmark']} ({result['protocol']} protocol, split {result['split']}, {result['n_samples']} pairs)"
    w = max([len(k) for k in keys] + [6])
    lines = [title, f"{'metric':<{w}}  value", f"{'-' * w}  ----------"]
    for k in keys:
        v = m[k]
        lines.append(f"{k:<{w}}  {v:d}" if isinstance(v, int) else f"{k:<{w}}  {v:.4f}")
    if not keys:
        lines.append("(no ground truth in this split: nothing scored)")
    for region, rm in (result.get("regions") or {}).items():
        for k in [k for k in rm if k.startswith(("epe", "bad"))]:
            label = f"{region}/{k}"
            lines.append(f"{label:<{w}}  {rm[k]:.4f}")
    for kind in result.get("regions_missing") or []:
        lines.append(f"(no {kind} regions: the dataset has no masks for them)")
    runtime = result.get("runtime_s")
    if isinstance(runtime, float) and math.isfinite(runtime):
        lines.append(f"{'s/pair':<{w}}  {runtime:.4f}")  # the predictor's mean time per pair
    return "\n".join(lines)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None  # strict JSON has no NaN/inf
    if isinstance(x, np.integer):
        return int(x)
    return x


def write_json(path: str, result: Dict[str, Any]) -> None:
    """Write ``result`` as strict JSON (NaN/inf → null), atomically."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_write(path) as f:
        f.write(json.dumps(_jsonable(result), indent=2, sort_keys=False).encode("utf-8"))
