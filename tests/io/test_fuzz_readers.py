"""Every reader survives damaged files: a seeded fuzz run (benchmarks/_fuzz_cases.py) in a subprocess.

Each of ~2200 cases (45 per reader, 49 readers: formats, calib, encodings, encodings_fts and the
dataset GT paths) must load to a valid result or raise FormatError: no other exception, no case over
10 s, no MemoryError under an address-space limit of the process size + 1.5 GiB. The long run is
``benchmarks/fuzz_readers.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from monsterpp.io.formats import FormatError, read_pfm

pytest.importorskip("OpenEXR")
pytest.importorskip("h5py")

ENGINE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "benchmarks", "_fuzz_cases.py")


def test_seeded_fuzz_of_every_reader():
    out = subprocess.run([sys.executable, ENGINE, "--cases-per-reader", "45", "--seed", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    s = json.loads(out.stdout.strip().splitlines()[-1])
    assert s["readers"] >= 45 and s["cases"] == 45 * s["readers"] >= 2000
    assert s["failures"] == [], json.dumps(s["failures"][:10], indent=1)
    # both outcomes happen: the mutations are neither all harmless nor all fatal
    assert s["loaded"] > 50 and s["format_errors"] > 1000
    for name in ("formats.read_pfm[Pf]", "calib.read_middlebury_calib", "encodings.read_exr",
                 "encodings.read_npy_disparity", "datasets.MiddEval3[calib]"):
        assert s["per_reader"][name]["cases"] == 45


def _write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data)
    return str(p)


def test_declared_sizes_are_checked_before_allocating(tmp_path):
    import io
    import zlib

    import numpy as np
    from PIL import Image

    from monsterpp.io import encodings as enc
    from monsterpp.io.calib import read_middlebury_calib

    # PFM promising 10^5 x 10^5 floats with 4 bytes behind the header
    with pytest.raises(FormatError, match="truncated"):
        read_pfm(_write(tmp_path, "a.pfm", b"Pf\n100000 100000\n-1.0\n\0\0\0\0"))
    # .npy header declaring (100000, 100000) float64 (80 GB) over 16 bytes of data
    b = io.BytesIO()
    np.lib.format.write_array_header_1_0(b, {"descr": "<f8", "fortran_order": False, "shape": (100000, 100000)})
    with pytest.raises(FormatError, match="pixel limit|truncated"):
        enc.read_npy_disparity(_write(tmp_path, "a.npy", b.getvalue() + b"\0" * 16))
    # PNG whose IHDR (with a correct CRC) claims 60000 x 60000
    png = io.BytesIO()
    Image.fromarray(np.zeros((4, 4), np.uint16)).save(png, format="PNG")
    data = png.getvalue()
    ihdr = (60000).to_bytes(4, "big") * 2 + data[24:29]
    data = data[:16] + ihdr + zlib.crc32(b"IHDR" + ihdr).to_bytes(4, "big") + data[33:]
    with pytest.raises(FormatError, match="pixel limit|declares|exceeds limit|corrupt"):
        enc.read_png_uint16(_write(tmp_path, "a.png", data))
    # calib.txt with an overflowing width
    calib = (b"cam0=[1 0 1; 0 1 1; 0 0 1]\ncam1=[1 0 1; 0 1 1; 0 0 1]\nbaseline=1\nwidth=1e999\nheight=2\n")
    with pytest.raises(FormatError, match="width"):
        read_middlebury_calib(_write(tmp_path, "calib.txt", calib))
