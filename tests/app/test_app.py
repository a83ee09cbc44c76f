"""The browser app: its computation (with a fake model), the GLB writer, and the real thing in a headless
Chromium (Debian's ``chromium`` driven by Playwright) against ``monsterpp app`` on loopback."""

from __future__ import annotations

import importlib.util
import io
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch
from PIL import Image

from _support.io import REPO_ROOT, SAMPLE_DIR, FakeStereoModel, expected_fake_disparity, random_rgb
from monsterpp.app import ModelCache, estimate, sample_pair
from monsterpp.core.errors import InputError
from monsterpp.io.formats import read_image, read_kitti_disparity, read_pfm
from monsterpp.io.pointclouds import write_glb
from monsterpp.io.viz import colorize_disparity

CHROMIUM = "/usr/bin/chromium"
SCREENSHOT = os.path.join(REPO_ROOT, "docs", "app_screenshot.png")


def read_glb(path):
    """Parse a binary glTF by hand: (json document, positions (N, 3), RGBA colours (N, 4) or None)."""
    data = open(path, "rb").read()
    magic, version, total = struct.unpack_from("<III", data, 0)
    assert (magic, version, total) == (0x46546C67, 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0
    binary = data[28 + jlen:28 + jlen + blen]
    prim = doc["meshes"][0]["primitives"][0]
    assert prim["mode"] == 0  # POINTS

    def accessor(i, dtype, width):
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        arr = np.frombuffer(binary, dtype, acc["count"] * width, view["byteOffset"])
        return arr.reshape(acc["count"], width), acc

    pos, acc = accessor(prim["attributes"]["POSITION"], "<f4", 3)
    np.testing.assert_allclose(acc["min"], pos.min(0))
    np.testing.assert_allclose(acc["max"], pos.max(0))
    col = accessor(prim["attributes"]["COLOR_0"], "u1", 4)[0] if "COLOR_0" in prim["attributes"] else None
    return doc, pos, col


def test_write_glb_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(7, 3)).astype(np.float32)
    cols = rng.integers(0, 256, (7, 3), dtype=np.uint8)
    write_glb(tmp_path / "c.glb", pts, cols)
    _, pos, col = read_glb(tmp_path / "c.glb")
    np.testing.assert_array_equal(pos, pts)
    np.testing.assert_array_equal(col[:, :3], cols)
    assert (col[:, 3] == 255).all()
    write_glb(tmp_path / "p.glb", pts)
    assert read_glb(tmp_path / "p.glb")[2] is None
    with pytest.raises(InputError, match="finite"):
        write_glb(tmp_path / "x.glb", np.array([[0, 0, np.inf]], np.float32))
    with pytest.raises(InputError, match="N >= 1"):
        write_glb(tmp_path / "x.glb", np.zeros((0, 3), np.float32))


def test_estimate_writes_every_file_and_a_scaled_cloud(tmp_path):
    left, right = random_rgb(40, 60, seed=1), random_rgb(40, 60, seed=2)
    res = estimate(FakeStereoModel(iters=4), left, right, iters=3, focal_px=100.0, baseline=0.5,
                   out_dir=str(tmp_path))
    disp = expected_fake_disparity(left, iters=3)  # 0 (the slider's "default") would have given iters=4
    np.testing.assert_allclose(res.disparity, disp, atol=1e-6)
    np.testing.assert_array_equal(res.color, colorize_disparity(disp))
    names = sorted(os.path.basename(f) for f in res.files)
    assert names == ["disparity.pfm", "disparity.png", "disparity_color.png", "pointcloud.glb", "pointcloud.ply"]
    np.testing.assert_allclose(read_pfm(tmp_path / "disparity.pfm"), disp)
    np.testing.assert_allclose(read_kitti_disparity(tmp_path / "disparity.png")[0], disp, atol=1 / 256)
    np.testing.assert_array_equal(read_image(tmp_path / "disparity_color.png"), res.color)
    # Every pixel has disparity >= 1.5 px here, so all 2400 reach the PLY; depth = f B / d.
    ply = open(tmp_path / "pointcloud.ply", "rb").read()
    assert b"element vertex 2400\n" in ply
    _, pos, col = read_glb(res.glb)
    assert len(pos) == 2400
    z = -(pos[:, 2])  # the viewer's copy is centred and has z flipped
    np.testing.assert_allclose(np.ptp(z), np.ptp(100.0 * 0.5 / disp), rtol=1e-4)
    np.testing.assert_array_equal(col[:, :3], left.reshape(-1, 3))
    assert "60x40 pair" in res.summary and "2400 points" in res.summary


class _ConfidentFake(FakeStereoModel):
    """The stand-in with a confidence output, as the real models have (``return_confidence``)."""

    supports_confidence = True

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, return_confidence=False):
        disp = super().forward(left, right, iters=iters, test_mode=test_mode, max_disp=max_disp)
        return (disp, torch.sigmoid(disp - 10.0)) if return_confidence else disp


def test_estimate_shows_the_confidence_when_the_model_has_one(tmp_path):
    left, right = random_rgb(40, 60, seed=1), random_rgb(40, 60, seed=2)
    res = estimate(_ConfidentFake(iters=4), left, right, iters=3, focal_px=100.0, baseline=0.5, out_dir=str(tmp_path))
    disp = expected_fake_disparity(left, iters=3)
    want = 1.0 / (1.0 + np.exp(-(disp - 10.0)))
    np.testing.assert_allclose(read_pfm(tmp_path / "confidence.pfm"), want, atol=1e-5)
    assert res.confidence_image is not None and res.confidence_image.shape == (40, 60, 3)
    # a model without a confidence output (the plain stand-in above) gets none, and no error
    assert estimate(FakeStereoModel(), left, right, out_dir=str(tmp_path / "b")).confidence_image is None


def test_estimate_errors_and_the_model_cache(tmp_path):
    model = FakeStereoModel()
    with pytest.raises(InputError, match="no right image"):
        estimate(model, random_rgb(32, 32), None, out_dir=str(tmp_path))
    with pytest.raises(InputError, match="differ in size: left is 32x32, right is 32x40"):
        estimate(model, random_rgb(32, 32), random_rgb(32, 40), out_dir=str(tmp_path))
    loads = []
    cache = ModelCache(loader=lambda spec, device: loads.append(spec) or FakeStereoModel())
    a = cache.get(" a.pth ")
    assert cache.get("a.pth") is a and loads == ["a.pth"]
    assert cache.get("b.pth") is not a and loads == ["a.pth", "b.pth"]
    with pytest.raises(InputError, match="no weights given"):
        cache.get("  ")
    with pytest.raises(FileNotFoundError, match="checkpoint not found: .*nope.pth"):
        ModelCache().get(str(tmp_path / "nope.pth"))


def test_an_upload_above_the_pixel_limit_or_the_memory_budget_is_refused_in_one_line(tmp_path):
    """Uploads are files the app reads: a declared size above the pixel limit is refused before it is decoded,
    and a pair too large for the memory budget before the network runs."""
    import zlib

    small = tmp_path / "small.png"
    Image.fromarray(random_rgb(32, 48)).save(small)
    png = bytearray(small.read_bytes())
    struct.pack_into(">II", png, 16, 9000, 9000)  # IHDR: 81 Mpx declared, a few bytes of pixels
    struct.pack_into(">I", png, 29, zlib.crc32(bytes(png[12:29])) & 0xFFFFFFFF)
    huge = tmp_path / "huge.png"
    huge.write_bytes(bytes(png))
    with pytest.raises(InputError, match=r"declared size 9000x9000 exceeds the 67108864-pixel limit"):
        estimate(FakeStereoModel(), str(huge), str(small), out_dir=str(tmp_path / "o"))
    with pytest.raises(InputError, match=r"^a 32x64 pair \(padded\) does not fit `max_memory` 0.00 GiB"):
        estimate(FakeStereoModel(), str(small), str(small), out_dir=str(tmp_path / "o"), max_memory=1024)


def test_the_sample_pair_is_found():
    assert sample_pair() == (os.path.join(SAMPLE_DIR, "left.png"), os.path.join(SAMPLE_DIR, "right.png"))


# ------------------------------------------------------------------------------- in a real browser
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def app_server(tmp_path):
    """``monsterpp app`` on a random loopback port with random tiny weights: (url, weights path, log)."""
    # find_spec, not import: the server runs in its own process, and Gradio's import would otherwise
    # leave its side effects (threads, warnings filters, ...) in this one for every later test.
    if importlib.util.find_spec("gradio") is None:
        pytest.skip("the app needs Gradio (pip install 'monsterpp[app]')")
    import torch

    import monsterpp

    torch.manual_seed(0)
    weights = str(tmp_path / "tiny.safetensors")
    monsterpp.save_model(monsterpp.create_model("monsterpp_tiny", max_disp=64), weights)
    port = _free_port()
    env = dict(os.environ, GRADIO_ANALYTICS_ENABLED="False", GRADIO_TEMP_DIR=str(tmp_path / "gradio"),
               PYTHONUNBUFFERED="1")
    env.pop("MONSTERPP_WEIGHTS", None)
    proc = subprocess.Popen([sys.executable, "-m", "monsterpp.cli", "app", "--weights", weights, "--port", str(port),
                             "--device", "cpu"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, cwd=str(tmp_path))
    log = []
    ready = threading.Event()

    def pump():
        for line in proc.stdout:
            log.append(line)
            if "serving on" in line:
                ready.set()

    threading.Thread(target=pump, daemon=True).start()
    deadline = time.time() + 400  # importing Gradio and torch takes a while on a busy 2-core machine
    while not ready.is_set() and proc.poll() is None and time.time() < deadline:
        ready.wait(1.0)
    try:
        if not ready.is_set():
            pytest.fail("monsterpp app did not start:\n" + "".join(log))
        assert f"serving on http://127.0.0.1:{port}" in "".join(log)
        yield f"http://127.0.0.1:{port}/", weights, log
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


def _launch_chromium(playwright, profile):
    args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"]
    return playwright.chromium.launch_persistent_context(str(profile), executable_path=CHROMIUM, headless=True,
                                                         args=args, viewport={"width": 1280, "height": 900})


def test_app_in_headless_chromium(app_server, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="the browser test needs Playwright (pip install playwright)")
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"no Chromium at {CHROMIUM}: install Debian's chromium package "
                    "(bash scripts/install_browser.sh, which .ci/run calls)")
    url, weights, log = app_server
    iters = 2  # few GRU iterations keep the CPU forward pass short; the page's slider sets them
    profile = tmp_path / "profile"
    profile.mkdir()  # an empty --user-data-dir: no state from any earlier run
    with sync_api.sync_playwright() as p:
        ctx = _launch_chromium(p, profile)
        try:
            page = ctx.new_page()
            page.goto(url, wait_until="domcontentloaded", timeout=120_000)
            page.wait_for_selector("#run_button", timeout=120_000)
            assert page.locator("#weights textarea, #weights input").first.input_value() == weights
            page.locator("#left_image input[type=file]").set_input_files(os.path.join(SAMPLE_DIR, "left.png"))
            page.locator("#right_image input[type=file]").set_input_files(os.path.join(SAMPLE_DIR, "right.png"))
            page.wait_for_selector("#left_image img", timeout=60_000)
            page.wait_for_selector("#right_image img", timeout=60_000)
            box = page.locator("#iters input[type=number]")
            box.fill(str(iters))
            box.press("Enter")
            page.click("#run_button")
            shown = page.wait_for_selector("#disparity_image img", timeout=400_000)
            page.wait_for_function("document.querySelector('#status').innerText.includes('pair')", timeout=60_000)
            status = page.locator("#status").inner_text()
            png = page.request.get(shown.get_attribute("src")).body()
            downloads = page.locator("#downloads").inner_text().replace("\n", "")  # "disparity" ".pfm" apart
            viewer = page.wait_for_selector("#point_cloud canvas", timeout=60_000)
            # Let the viewer load and draw the cloud before the screenshot (not asserted: a browser
            # without WebGL would still show everything else).
            deadline = time.time() + 60
            while time.time() < deadline:
                try:  # a software-rendered WebGL canvas can be slow to capture on a loaded machine
                    drawn = np.asarray(Image.open(io.BytesIO(viewer.screenshot(timeout=20_000))).convert("L"))
                except sync_api.Error:
                    break
                if drawn.std() > 10:
                    break
                page.wait_for_timeout(1000)
            shot = tmp_path / "app.png"
            page.screenshot(path=str(shot), full_page=True, timeout=180_000)
        finally:
            ctx.close()

    shown_img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert shown_img.shape == (256, 512, 3)
    assert shown_img.std() > 5 and len(np.unique(shown_img.reshape(-1, 3), axis=0)) > 50  # not blank
    # The page shows what the Python API gives for the same weights, pair and iterations.
    import monsterpp

    model = monsterpp.load_model(weights)
    expected = colorize_disparity(monsterpp.predict(model, os.path.join(SAMPLE_DIR, "left.png"),
                                                    os.path.join(SAMPLE_DIR, "right.png"), iters=iters))
    diff = np.abs(shown_img.astype(np.int16) - expected.astype(np.int16))
    assert diff.mean() < 1.0 and np.percentile(diff, 99) <= 4, (diff.mean(), np.percentile(diff, 99))
    assert "512x256 pair" in status
    for name in ("disparity.pfm", "disparity.png", "disparity_color.png", "pointcloud.ply", "pointcloud.glb"):
        assert name in downloads
    img = Image.open(shot)
    assert img.width == 1280 and img.height > 900
    if os.environ.get("MONSTERPP_UPDATE_SCREENSHOT") == "1":
        img.save(SCREENSHOT, optimize=True)
