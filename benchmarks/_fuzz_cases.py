"""Seeded fuzzing of every file reader: mutated, truncated and random inputs, huge declared sizes.

Each case writes one damaged file (valid seed files are made with the package's writers or plain
numpy / Pillow / OpenEXR / h5py) and calls a reader on it. A case passes when the reader either
returns a valid result (arrays of the documented shapes; finite disparity wherever it says valid)
or raises :class:`monsterpp.io.formats.FormatError` (any subclass). Anything else fails: another
exception type, a case running longer than ``CASE_SECONDS`` (SIGALRM), or a MemoryError under the
address-space limit set before the loop (the process may grow by at most ``MEMORY_HEADROOM``).

Run as a script (``python benchmarks/_fuzz_cases.py --cases-per-reader 100 --seed 0``) it prints a JSON
summary; ``tests/io/test_fuzz_readers.py`` and ``benchmarks/fuzz_readers.py`` run it in a subprocess so
the limits never touch the caller.
"""

from __future__ import annotations

import argparse
import gzip
import io
import json
import os
import re
import resource
import signal
import sys
import tempfile
import time
import zlib
from typing import Any, Callable, Dict, List, Tuple

import numpy as np
from PIL import Image

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src"))

from monsterpp.data import encodings_fts as fts  # noqa: E402
from monsterpp.io import calib  # noqa: E402
from monsterpp.io import encodings as enc  # noqa: E402
from monsterpp.io.formats import FormatError, read_image, read_kitti_disparity, read_pfm, write_pfm  # noqa: E402

CASE_SECONDS = 10
MEMORY_HEADROOM = 1536 << 20
H, W = 12, 20


# ----------------------------------------------------------------------------- seed files
def _png_bytes(arr: np.ndarray) -> bytes:
    b = io.BytesIO()
    Image.fromarray(arr).save(b, format="PNG")
    return b.getvalue()


def _npy_bytes(arr: np.ndarray) -> bytes:
    b = io.BytesIO()
    np.save(b, arr)
    return b.getvalue()


def _pfm_bytes(arr: np.ndarray, tmp: str) -> bytes:
    p = os.path.join(tmp, "seed.pfm")
    write_pfm(p, arr)
    with open(p, "rb") as f:
        return f.read()


def _exr_bytes(arr: np.ndarray, tmp: str) -> bytes:
    import OpenEXR
    p = os.path.join(tmp, "seed.exr")
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": arr.astype(np.float32)}).write(p)
    with open(p, "rb") as f:
        return f.read()


def _h5_bytes(arr: np.ndarray, tmp: str) -> bytes:
    import h5py
    p = os.path.join(tmp, "seed.h5")
    with h5py.File(p, "w") as f:
        f.create_dataset("disparity", data=arr)
    with open(p, "rb") as f:
        return f.read()


def _jpeg_bytes(arr: np.ndarray) -> bytes:
    b = io.BytesIO()
    Image.fromarray(arr).save(b, format="JPEG")
    return b.getvalue()


CALIB = (b"cam0=[100.5 0 10; 0 100.5 6; 0 0 1]\ncam1=[100.5 0 13; 0 100.5 6; 0 0 1]\ndoffs=3\n"
         b"baseline=176.252\nwidth=20\nheight=12\nndisp=16\nisint=0\nvmin=2\nvmax=20\ndyavg=0.1\ndymax=0.3\n")


# ----------------------------------------------------------------------------- validators
def _arr(x: Any) -> None:
    assert isinstance(x, np.ndarray) and x.ndim in (2, 3) and x.size > 0, type(x)


def _disp_valid(x: Any) -> None:
    d, v = x
    assert isinstance(d, np.ndarray) and d.dtype == np.float32 and d.ndim == 2 and d.size > 0, (d.dtype, d.shape)
    assert isinstance(v, np.ndarray) and v.dtype == bool and v.shape == d.shape
    assert np.isfinite(d[v]).all(), "non-finite disparity marked valid"


def _float_disp(x: Any) -> None:
    assert isinstance(x, np.ndarray) and x.dtype == np.float32 and x.ndim == 2 and x.size > 0


def _calib(x: Any) -> None:
    assert isinstance(x, calib.MiddleburyCalib) and x.width > 0 and x.height > 0 and np.isfinite(x.cam0).all()


def _finite_positive(x: Any) -> None:
    assert isinstance(x, float) and np.isfinite(x) and x > 0, x


def _pairs(x: Any) -> None:
    assert isinstance(x, list) and all(isinstance(e["left_camera"], fts.DynamicReplicaCamera) for e in x)


# ----------------------------------------------------------------------------- readers
Reader = Tuple[str, str, bytes, Callable[[str], Any], Callable[[Any], None]]


def readers(tmp: str) -> List[Reader]:
    """``(name, kind, seed bytes, read(path), validate(result))`` for every reader."""
    rng = np.random.RandomState(0)
    u16 = (rng.rand(H, W) * 60000).astype(np.uint16)
    u16[0, 0] = 0
    gray8 = (rng.rand(H, W) * 255).astype(np.uint8)
    rgb8 = (rng.rand(H, W, 3) * 255).astype(np.uint8)
    depth = (rng.rand(H, W) * 10 + 0.5).astype(np.float32)
    disp = (rng.rand(H, W) * 60).astype(np.float32)
    f16 = (rng.rand(H, W) * 8 + 0.5).astype(np.float16).view(np.uint16)
    png16, png8, pngrgb = _png_bytes(u16), _png_bytes(gray8), _png_bytes(rgb8)
    pfm1, pfm3 = _pfm_bytes(disp, tmp), _pfm_bytes(rgb8.astype(np.float32), tmp)
    npy = _npy_bytes(depth)
    exr = _exr_bytes(depth, tmp)
    h5 = _h5_bytes(np.repeat(np.repeat(disp, 2, 0), 2, 1), tmp)
    ft_json = json.dumps({"camera_settings": [{"intrinsic_settings": {"fx": 768.2}}]}).encode()
    kb_json = json.dumps({"fltFov": 60.0}).encode()
    frames = [{"sequence_name": "s", "frame_number": 0, "camera_name": c,
               "image": {"path": f"{c}.png", "size": [H, W]}, "depth": {"path": f"{c}_d.png"},
               "viewpoint": {"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "T": [t, 0, 0], "focal_length": [2.0, 2.0],
                             "principal_point": [0, 0], "intrinsics_format": "ndc_norm_image_bounds"}}
              for c, t in (("left", 0.0), ("right", 0.5))]
    jgz = gzip.compress(json.dumps(frames).encode())
    cams = (fts.DynamicReplicaCamera((H, W), (2, 2), (0, 0), (0, 0, 0)),
            fts.DynamicReplicaCamera((H, W), (2, 2), (0, 0), (0.5, 0, 0)))

    def with_sidecar(name: str, content: bytes, fn: Callable[[str, str], Any], first: bool) -> Callable[[str], Any]:
        side = os.path.join(tmp, name)
        with open(side, "wb") as f:
            f.write(content)
        return (lambda p: fn(p, side)) if first else (lambda p: fn(side, p))

    png16_side = os.path.join(tmp, "side16.png")
    exr_side = os.path.join(tmp, "side.exr")
    with open(png16_side, "wb") as f:
        f.write(png16)
    with open(exr_side, "wb") as f:
        f.write(exr)
    return [
        ("formats.read_pfm[Pf]", "pfm", pfm1, read_pfm, _arr),
        ("formats.read_pfm[PF]", "pfm", pfm3, read_pfm, _arr),
        ("formats.read_kitti_disparity", "png", png16, read_kitti_disparity, _disp_valid),
        ("formats.read_image[png]", "png", pngrgb, read_image, _arr),
        ("formats.read_image[jpeg]", "jpeg", _jpeg_bytes(rgb8), read_image, _arr),
        ("formats.read_image[png16]", "png", png16, read_image, _arr),
        ("calib.read_middlebury_calib", "calib", CALIB, calib.read_middlebury_calib, _calib),
        ("encodings.read_png_uint16", "png", png16, enc.read_png_uint16, _arr),
        ("encodings.read_png_gray8", "png", png8, enc.read_png_gray8, _arr),
        ("encodings.read_png_rgb8", "png", pngrgb, enc.read_png_rgb8, _arr),
        ("encodings.read_crestereo_disparity", "png", png16, enc.read_crestereo_disparity, _float_disp),
        ("encodings.read_sintel_disparity", "png", pngrgb, enc.read_sintel_disparity, _float_disp),
        ("encodings.read_fsd_disparity", "png", pngrgb, enc.read_fsd_disparity, _float_disp),
        ("encodings.read_tartanair_disparity", "npy", npy, enc.read_tartanair_disparity, _disp_valid),
        ("encodings.read_npy_disparity", "npy", npy, enc.read_npy_disparity, _float_disp),
        ("encodings.read_fallingthings_fx", "json", ft_json, enc.read_fallingthings_fx, _finite_positive),
        ("encodings.read_fallingthings_disparity[png]", "png", png16,
         with_sidecar("cam.json", ft_json, enc.read_fallingthings_disparity, True), _disp_valid),
        ("encodings.read_fallingthings_disparity[json]", "json", ft_json,
         lambda p: enc.read_fallingthings_disparity(png16_side, p), _disp_valid),
        ("encodings.read_vkitti2_disparity", "png", png16, enc.read_vkitti2_disparity, _disp_valid),
        ("encodings.read_kenburns_fov", "json", kb_json, enc.read_kenburns_fov, _finite_positive),
        ("encodings.read_exr", "exr", exr, enc.read_exr, _float_disp),
        ("encodings.read_kenburns_disparity[exr]", "exr", exr,
         with_sidecar("meta.json", kb_json, enc.read_kenburns_disparity, True), _disp_valid),
        ("encodings.read_kenburns_disparity[json]", "json", kb_json,
         lambda p: enc.read_kenburns_disparity(exr_side, p), _disp_valid),
        ("encodings.read_instereo2k_disparity", "png", png16, enc.read_instereo2k_disparity, _disp_valid),
        ("encodings.read_drivingstereo_disparity", "png", png16, enc.read_drivingstereo_disparity, _disp_valid),
        ("encodings.read_middlebury_legacy_disparity", "png", png8, enc.read_middlebury_legacy_disparity, _disp_valid),
        ("encodings_fts.read_va_disparity", "pfm", _pfm_bytes(depth, tmp), fts.read_va_disparity, _disp_valid),
        ("encodings_fts.read_simsin_disparity", "npy", npy, fts.read_simsin_disparity, _disp_valid),
        ("encodings_fts.read_unrealstereo4k_disparity", "npy", _npy_bytes(disp), fts.read_unrealstereo4k_disparity,
         _disp_valid),
        ("encodings_fts.read_spring_disparity", "h5", h5, fts.read_spring_disparity, _disp_valid),
        ("encodings_fts.read_stereoblur_disparity", "exr", _exr_bytes(disp, tmp), fts.read_stereoblur_disparity,
         _disp_valid),
        ("encodings_fts.read_dynamic_replica_annotations", "jgz", jgz, fts.read_dynamic_replica_annotations, _pairs),
        ("encodings_fts.read_dynamic_replica_disparity", "png", _png_bytes(f16),
         lambda p: fts.read_dynamic_replica_disparity(p, *cams), _disp_valid),
    ]


def _sample(s: Any) -> None:
    assert isinstance(s, dict) and s["left"].dtype == np.uint8
    _disp_valid((s["disp"], s["valid"]))
    for k in ("nocc", "occ"):
        if k in s:
            assert s[k].dtype == bool and s[k].shape == s["valid"].shape


def dataset_readers(tmp: str) -> List[Reader]:
    """Dataset GT readers: a tiny dataset in its real layout whose GT file (one role at a time) is
    replaced by the damaged input; the case reads sample 0 through ``__getitem__``."""
    from monsterpp.data import datasets as D
    import monsterpp.testing.layouts as F
    import monsterpp.testing.layouts_fts as G

    def rel(role: str) -> Callable[[Any], str]:
        return lambda ds: ds.records[0].disp if role == "disp" else ds.records[0].extra[role]

    specs = [
        ("KITTI2015", F.make_kitti, lambda r: D.KITTI2015(r), [("disp", "png")]),
        ("ETH3D", F.make_eth3d, lambda r: D.ETH3D(r), [("disp", "pfm"), ("mask0nocc", "png")]),
        ("MiddEval3", F.make_middeval3, lambda r: D.MiddEval3(r, "training", "H"),
         [("disp", "pfm"), ("mask0nocc", "png"), ("calib", "calib")]),
        ("SintelStereo", F.make_sintel, lambda r: D.SintelStereo(r), [("disp", "png"), ("occlusions", "png")]),
        ("FallingThings", F.make_fallingthings, lambda r: D.FallingThings(r), [("disp", "png"), ("camera_settings", "json")]),
        ("Booster", F.make_booster, lambda r: D.Booster(r), [("disp", "npy")]),
        ("VA", G.make_va, lambda r: D.VA(r), [("disp", "pfm")]),
        ("Spring", G.make_spring, lambda r: D.Spring(r), [("disp", "h5")]),
        ("StereoBlur", G.make_stereoblur, lambda r: D.StereoBlur(r), [("disp", "exr")]),
        ("DynamicReplica", G.make_dynamic_replica, lambda r: D.DynamicReplica(r), [("disp", "png")]),
        ("DrivingStereo", G.make_drivingstereo, lambda r: D.DrivingStereo(r, "rainy"), [("disp", "png")]),
    ]
    out: List[Reader] = []
    for name, make, build, roles in specs:
        root, _ = make(os.path.join(tmp, "ds_" + name))
        ds = build(root)
        for role, kind in roles:
            if role != "disp" and role not in ds.records[0].extra:
                continue
            target = rel(role)(ds)
            with open(target, "rb") as f:
                seed = f.read()

            def read(path: str, ds: Any = ds, target: str = target) -> Any:
                os.replace(path, target)  # the damaged file takes the GT file's place
                return ds[0]

            out.append((f"datasets.{name}[{role}]", kind, seed, read, _sample))
    return out


# ----------------------------------------------------------------------------- mutations
_TOKENS = [b"0", b"-1", b"1e999", b"-1e999", b"nan", b"inf", b"99999999999999999999999", b"4294967295",
           b"2147483647", b"65536", b"abc", b"", b"[1 2; 3]", b"1.5", b"-0", b"\x00", b"\xff\xfe"]


def _huge(rng: np.random.Generator) -> int:
    return int(rng.choice([0, 1, 2, 65535, 65536, 100000, 1 << 20, (1 << 31) - 1, (1 << 32) - 1]))


def _mutate_header(kind: str, data: bytes, rng: np.random.Generator) -> bytes:
    if kind == "png" and data[12:16] == b"IHDR":
        ihdr = bytearray(data[16:29])
        ihdr[0:4] = (_huge(rng) & 0xFFFFFFFF).to_bytes(4, "big")
        ihdr[4:8] = (_huge(rng) & 0xFFFFFFFF).to_bytes(4, "big")
        if rng.random() < 0.3:
            ihdr[8] = int(rng.choice([1, 2, 4, 8, 16, 32]))   # bit depth
            ihdr[9] = int(rng.choice([0, 2, 3, 4, 6, 7]))     # colour type
        crc = zlib.crc32(b"IHDR" + bytes(ihdr)).to_bytes(4, "big")  # a valid CRC: get past the checksum
        return data[:16] + bytes(ihdr) + crc + data[33:]
    if kind == "pfm":
        m = re.match(rb"(P[Ff])\s+(\d+)\s+(\d+)\s+(\S+)\s", data)
        if m:
            toks = [m.group(1), str(_huge(rng)).encode(), str(_huge(rng)).encode(), m.group(4)]
            i = int(rng.integers(0, 4))
            toks[i] = _TOKENS[int(rng.integers(len(_TOKENS)))] if rng.random() < 0.5 else toks[i]
            return b"%s\n%s %s\n%s\n" % tuple(toks) + data[m.end():]
    if kind == "npy":
        b = io.BytesIO()
        shape = tuple(_huge(rng) for _ in range(int(rng.integers(1, 4))))
        descr = str(rng.choice(["<f4", "<f8", ">f4", "|u1", "<i8", "<c8", "|O", "<U3", "|V8"]))
        try:
            np.lib.format.write_array_header_1_0(b, {"descr": descr, "fortran_order": bool(rng.random() < 0.2),
                                                     "shape": shape})
        except ValueError:
            return data
        return b.getvalue() + data[128:]
    if kind == "exr":
        i = data.find(b"dataWindow\x00box2i\x00")
        if i >= 0:
            j = i + len(b"dataWindow\x00box2i\x00") + 4
            vals = np.array([int(rng.integers(-(1 << 31), 1 << 31)) if rng.random() < 0.5 else _huge(rng) - (1 << 31) * 0
                             for _ in range(4)], dtype=np.int64).astype("<i4")
            return data[:j] + vals.tobytes() + data[j + 16:]
    if kind in ("calib", "json"):
        nums = list(re.finditer(rb"-?\d+(\.\d+)?", data))
        if nums:
            m = nums[int(rng.integers(len(nums)))]
            return data[:m.start()] + _TOKENS[int(rng.integers(len(_TOKENS)))] + data[m.end():]
    if kind == "jgz":
        raw = gzip.decompress(data)
        return gzip.compress(_mutate_header("json", raw, rng) if rng.random() < 0.7 else raw[: int(rng.integers(len(raw)))])
    return _mutate_bytes(data, rng)


def _mutate_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        if not b:
            break
        i = int(rng.integers(len(b)))
        op = rng.random()
        if op < 0.5:
            b[i] ^= 1 << int(rng.integers(8))
        elif op < 0.8:
            b[i] = int(rng.integers(256))
        else:
            b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 16)), dtype=np.uint8))
    return bytes(b)


def mutate(kind: str, seed: bytes, rng: np.random.Generator) -> Tuple[str, bytes]:
    """One damaged input: ``(strategy, bytes)``."""
    r = rng.random()
    if r < 0.08:
        return "random", bytes(rng.integers(0, 256, int(rng.integers(0, 2048)), dtype=np.uint8))
    if r < 0.10:
        return "empty", b""
    if r < 0.30:
        return "truncate", seed[: int(rng.integers(0, len(seed)))]
    if r < 0.55:
        return "header", _mutate_header(kind, seed, rng)
    if r < 0.60:
        return "header+truncate", _mutate_header(kind, seed, rng)[: int(rng.integers(1, len(seed) + 1))]
    if r < 0.65:
        return "prefix", seed[:2] + bytes(rng.integers(0, 256, int(rng.integers(1, 512)), dtype=np.uint8))
    return "bytes", _mutate_bytes(seed, rng)


# ----------------------------------------------------------------------------- driver
class _Timeout(BaseException):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise _Timeout()


def _limit_memory() -> None:
    with open("/proc/self/status") as f:
        vm = int(re.search(r"VmSize:\s+(\d+) kB", f.read()).group(1)) * 1024
    resource.setrlimit(resource.RLIMIT_AS, (vm + MEMORY_HEADROOM, resource.getrlimit(resource.RLIMIT_AS)[1]))


def run(cases_per_reader: int, seed: int, only: str = "") -> Dict[str, Any]:
    """Fuzz every reader ``cases_per_reader`` times; returns the summary (see the module docstring)."""
    import OpenEXR  # noqa: F401 - imported before the memory limit
    import h5py  # noqa: F401
    with tempfile.TemporaryDirectory() as tmp:
        rs = [r for r in readers(tmp) + dataset_readers(tmp) if only in r[0]]
        _limit_memory()
        signal.signal(signal.SIGALRM, _alarm)
        summary: Dict[str, Any] = {"cases": 0, "loaded": 0, "format_errors": 0, "failures": [], "per_reader": {}}
        t0 = time.perf_counter()
        for k, (name, kind, data, read, check) in enumerate(rs):
            rng = np.random.default_rng([seed, k])
            stats: Dict[str, Any] = {"cases": 0, "loaded": 0, "format_errors": 0}
            t_reader = time.perf_counter()
            ext = {"png": ".png", "jpeg": ".jpg", "pfm": ".pfm", "npy": ".npy", "exr": ".exr", "h5": ".dsp5",
                   "calib": ".txt", "json": ".json", "jgz": ".jgz"}[kind]
            for i in range(cases_per_reader):
                strategy, blob = mutate(kind, data, rng)
                path = os.path.join(tmp, f"case{ext}")
                with open(path, "wb") as f:
                    f.write(blob)
                outcome = None
                signal.alarm(CASE_SECONDS)
                try:
                    res = read(path)
                    check(res)
                    stats["loaded"] += 1
                except FormatError:
                    stats["format_errors"] += 1
                except _Timeout:
                    outcome = f"hang (> {CASE_SECONDS} s)"
                except AssertionError as e:
                    outcome = f"returned an invalid result: {e}"
                except MemoryError:
                    outcome = "memory blow-up (MemoryError under the address-space limit)"
                except Exception as e:  # noqa: BLE001 - that is what we are looking for
                    outcome = f"{type(e).__name__}: {str(e)[:200]}"
                finally:
                    signal.alarm(0)
                stats["cases"] += 1
                if outcome is not None:
                    summary["failures"].append({"reader": name, "case": i, "strategy": strategy,
                                                "input_head": blob[:48].hex(), "outcome": outcome})
            stats["seconds"] = round(time.perf_counter() - t_reader, 3)
            summary["per_reader"][name] = stats
            for key in ("cases", "loaded", "format_errors"):
                summary[key] += stats[key]
        summary["seconds"] = time.perf_counter() - t0
        summary["readers"] = len(rs)
        return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases-per-reader", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="", help="readers whose name contains this")
    a = ap.parse_args()
    print(json.dumps(run(a.cases_per_reader, a.seed, a.only)))


if __name__ == "__main__":
    main()
