"""Applications that show a model to a person: the browser app (``monsterpp app``, Gradio) and the demo.

Imports: stream, eval, inference, runtimes, models, weights, io, core.

Upload a rectified pair (or take the shipped sample), pick the weights and iterations, and see the
disparity, the per-pixel confidence (for models that declare ``supports_confidence``) and a 3-D point
cloud; every result can be downloaded (PFM, 16-bit PNG, colour PNG, PLY, GLB).

:func:`estimate` is the whole computation, plain Python without Gradio, so it is tested directly;
:func:`build_app` only lays it out. Gradio is imported by :func:`build_app` alone.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Tuple

import numpy as np

from monsterpp.app.demo import sample_dir
from monsterpp.core.errors import InputError, MonsterError

__all__ = ["AppResult", "ModelCache", "estimate", "build_app", "sample_pair", "SAMPLE_DIR", "MAX_VIEW_POINTS"]

# assets/sample/ of a source checkout (the package is installed editable from it).
SAMPLE_DIR = sample_dir()
# The browser's viewer gets at most this many points (the PLY download keeps them all): more only
# slows the page down without showing more at screen resolution.
MAX_VIEW_POINTS = 120_000


def sample_pair() -> Optional[Tuple[str, str]]:
    """Paths of the shipped sample pair, or None when the package runs outside its source tree."""
    left, right = SAMPLE_DIR / "left.png", SAMPLE_DIR / "right.png"
    return (str(left), str(right)) if left.is_file() and right.is_file() else None


class ModelCache:
    """Loads each weights spec once (a path, or a registered name such as ``default``) and keeps the
    latest model.

    ``loader(spec, device)`` defaults to :func:`monsterpp.models.factory.load_model` of the resolved file
    (:func:`monsterpp.weights.resolve_weights`), whose path is then :attr:`weights_file` (it keys the
    graph runtimes' cache); one model at a time is kept, since two large models would not fit where one
    barely does.
    """

    def __init__(self, device: Any = "cpu", loader: Optional[Callable[[str, Any], Any]] = None) -> None:
        self.device = device
        self._loader = loader
        self._key: Optional[str] = None
        self._model: Any = None
        self._lock = threading.Lock()
        self.weights_file: Optional[str] = None

    def get(self, spec: str) -> Any:
        spec = (spec or "").strip()
        if not spec:
            raise InputError("no weights given: enter a checkpoint path (for example Mix_all_large.pth) "
                             "or set MONSTERPP_WEIGHTS before starting the app")
        with self._lock:
            if spec != self._key:
                path = None
                if self._loader is not None:
                    model = self._loader(spec, self.device)
                else:
                    from monsterpp.models.factory import load_model
                    from monsterpp.weights import resolve_weights

                    path = str(resolve_weights(spec))  # a file, or a registered name (monsterpp weights list)
                    model = load_model(path, device=self.device)
                self._key, self._model, self.weights_file = spec, model, path
            return self._model


@dataclass
class AppResult:
    """What one run produced: the colour disparity (uint8 ``(H, W, 3)``), the disparity itself (float32
    ``(H, W)``), the confidence shown as an image (or None), the viewer's GLB, every downloadable file,
    and the monocular branch's disparity (aligned to the stereo one, :mod:`monsterpp.inference.results`) in the
    disparity's colours (or None for a model without a monocular branch)."""

    color: np.ndarray
    disparity: np.ndarray
    confidence_image: Optional[np.ndarray]
    glb: Optional[str]
    files: List[str] = field(default_factory=list)
    summary: str = ""
    mono_image: Optional[np.ndarray] = None


def _as_rgb(image: Any, name: str) -> np.ndarray:
    if image is None:
        raise InputError(f"no {name} image: upload both views of the pair (or use the sample pair)")
    from monsterpp.io.formats import check_pixels, read_image

    if isinstance(image, (str, os.PathLike)):
        return read_image(image)  # refuses a declared size above the pixel limit before decoding
    arr = np.asarray(image)
    if arr.ndim >= 2:
        check_pixels(arr.shape[0], arr.shape[1], f"the {name} image", hint="")
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise InputError(f"the {name} image must be an RGB picture, got an array of shape {arr.shape}")
    if arr.dtype != np.uint8:
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(arr[..., :3])


def estimate(model: Any, left: Any, right: Any, *, iters: Optional[int] = None, focal_px: float = 0.0,
             baseline: float = 1.0, out_dir: Optional[str] = None, runtime: Any = "torch",
             max_memory: Optional[Any] = None) -> AppResult:
    """Run ``model`` on a pair and write everything the app offers into ``out_dir`` (a new temporary
    folder by default).

    ``focal_px`` (0: the image width, a ~53 degree field of view) and ``baseline`` (its unit is the
    cloud's) only scale the point cloud; without a calibration the cloud's shape is right up to scale.
    Pixels with less than 1 px of disparity (farther than ``focal_px * baseline``) are left out of it.
    ``runtime``: what runs the network (by name, or a runtime object). ``max_memory``: the pair's memory
    budget (``"auto"``: this machine's memory): a larger pair runs in row strips, or is refused in one line.
    The views are files (read with the pixel limit checked before decoding) or arrays. The pair runs through
    :func:`monsterpp.stream.process.process_pair`.
    """
    from monsterpp.io.depth import disparity_to_pointcloud
    from monsterpp.io.formats import write_image, write_pfm
    from monsterpp.io.pointclouds import write_glb, write_ply
    from monsterpp.io.viz import colorize_disparity, turbo
    from monsterpp.stream.options import ExtraOptions
    from monsterpp.stream.process import process_pair
    from monsterpp.stream.writers import write_disparity

    lrgb, rrgb = _as_rgb(left, "left"), _as_rgb(right, "right")
    if lrgb.shape != rrgb.shape:
        raise InputError(f"the views differ in size: left is {lrgb.shape[0]}x{lrgb.shape[1]}, right is "
                         f"{rrgb.shape[0]}x{rrgb.shape[1]} (HxW); a rectified pair has views of one size")
    iters = int(iters) if iters else None
    with_mono = getattr(model, "mono", None) is not None
    result = process_pair(model, lrgb, rrgb, iters=iters, runtime=runtime, options=ExtraOptions(save_mono=with_mono),
                          confidence=getattr(model, "supports_confidence", False), max_memory=max_memory).prediction
    disp, confidence = np.asarray(result.disparity, dtype=np.float32), result.confidence

    out_dir = out_dir or tempfile.mkdtemp(prefix="monsterpp_app_")
    os.makedirs(out_dir, exist_ok=True)
    path = lambda name: os.path.join(out_dir, name)  # noqa: E731
    color = colorize_disparity(disp)  # shown on the page and written as disparity_color.png
    write_disparity(path("disparity"), disp, color=False)  # disparity.pfm and .png
    write_image(path("disparity_color.png"), color)
    files = [path("disparity.pfm"), path("disparity.png"), path("disparity_color.png")]

    mono_img = None
    if with_mono:
        from monsterpp.stream.writers import mono_color, write_mono

        names = ("mono.pfm", "mono_disparity.pfm", "mono_color.png")
        write_mono(out_dir + os.sep, result, names)
        mono_img = mono_color(result)
        files += [path(n) for n in names]

    conf_img = None
    if confidence is not None:
        conf = np.asarray(confidence, dtype=np.float32)
        write_pfm(path("confidence.pfm"), conf)
        conf_img = turbo(np.clip(conf, 0.0, 1.0))
        write_image(path("confidence.png"), conf_img)
        files += [path("confidence.pfm"), path("confidence.png")]

    h, w = disp.shape
    f = float(focal_px) if focal_px and focal_px > 0 else float(w)
    if not baseline or baseline <= 0:
        raise InputError(f"the baseline must be positive, got {baseline}")
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    points, colors = disparity_to_pointcloud(disp, K, float(baseline), image=lrgb, max_depth=f * float(baseline))
    glb = None
    if len(points):
        write_ply(path("pointcloud.ply"), points, colors)
        step = int(np.ceil(len(points) / MAX_VIEW_POINTS))
        view, view_colors = points[::step], colors[::step]
        # glTF is y up, z towards the viewer; centring keeps the viewer's orbit around the scene.
        view = (view - np.median(view, axis=0)) * np.array([1.0, -1.0, -1.0], np.float32)
        write_glb(path("pointcloud.glb"), view, view_colors)
        glb = path("pointcloud.glb")
        files += [path("pointcloud.ply"), glb]
    summary = (f"{w}x{h} pair, disparity {np.nanmin(disp):.2f} to {np.nanmax(disp):.2f} px; "
               f"{len(points)} points (focal {f:g} px, baseline {float(baseline):g})")
    return AppResult(color, disp, conf_img, glb, files, summary, mono_img)


def build_app(weights: Optional[str] = None, *, device: Any = "cpu", cache: Optional[ModelCache] = None,
              runtime: str = "torch", threads: Optional[int] = None, max_memory: Optional[Any] = "auto") -> Any:
    """The Gradio ``Blocks`` of the app (not launched). ``weights``: the checkpoint filled in at start
    (default ``$MONSTERPP_WEIGHTS``); the page can name another one, or pick a registered name.
    ``runtime``: the runtime selected at start (the page offers every one); ``threads``: its CPU threads;
    ``max_memory``: each pair's memory budget (:func:`estimate`). Uploads reach :func:`estimate` as files."""
    import gradio as gr

    from monsterpp.runtimes import make_runtime, runtime_names
    from monsterpp.weights.catalogue import weights_names

    cache = cache or ModelCache(device)
    default_weights = weights or os.environ.get("MONSTERPP_WEIGHTS", "")
    sample = sample_pair()

    workdir = tempfile.mkdtemp(prefix="monsterpp_app_")
    runs = [0]

    def run(left, right, spec, iters, focal, baseline, runtime_name):
        # Gradio copies returned files into its own cache, so the previous run's folder can go.
        shutil.rmtree(os.path.join(workdir, str(runs[0])), ignore_errors=True)
        runs[0] += 1
        try:
            model = cache.get(spec)
            options = {"threads": threads}
            if runtime_name != "torch":
                options["weights_file"] = cache.weights_file
            rt = make_runtime(runtime_name or "torch", **options)
            res = estimate(model, left, right, iters=iters, focal_px=focal or 0.0, baseline=baseline or 1.0,
                           out_dir=os.path.join(workdir, str(runs[0])), runtime=rt, max_memory=max_memory)
        except (MonsterError, OSError, ValueError) as e:
            raise gr.Error(str(e), print_exception=False) from None
        return [res.color, res.confidence_image, res.mono_image, res.glb, res.files, res.summary]

    with gr.Blocks(title="MonSter++ stereo") as demo:
        gr.Markdown("## MonSter++ stereo\nUpload a rectified stereo pair (left and right views of the same "
                    "size), then press **Estimate disparity**.")
        with gr.Row():
            # As files: the app reads them (the pixel limit checked before decoding), not Gradio.
            left = gr.Image(label="left view", type="filepath", image_mode="RGB", sources=["upload", "clipboard"],
                            elem_id="left_image")
            right = gr.Image(label="right view", type="filepath", image_mode="RGB", sources=["upload", "clipboard"],
                             elem_id="right_image")
        with gr.Row():
            spec = gr.Textbox(label="weights (checkpoint path or registered name)", value=default_weights,
                              elem_id="weights", placeholder="/path/to/Mix_all_large.pth")
            named = gr.Dropdown(choices=weights_names(), value=None, label="registered weights",
                                elem_id="weights_names")
            named.change(lambda name: name or gr.update(), inputs=named, outputs=spec)
            runtime_box = gr.Dropdown(choices=runtime_names(), value=runtime, label="runtime", elem_id="runtime")
            iters = gr.Slider(0, 64, value=0, step=1, label="iterations (0: the model's default)",
                              elem_id="iters")
        with gr.Accordion("point cloud scale", open=False):
            with gr.Row():
                focal = gr.Number(value=0, label="focal length in px (0: the image width)", elem_id="focal")
                baseline = gr.Number(value=1.0, label="baseline (the cloud's unit)", elem_id="baseline")
        with gr.Row():
            if sample is not None:
                use_sample = gr.Button("Use the sample pair", elem_id="sample_button")
                use_sample.click(lambda: sample, outputs=[left, right])
            go = gr.Button("Estimate disparity", variant="primary", elem_id="run_button")
        status = gr.Markdown(elem_id="status")
        with gr.Row():
            disp_img = gr.Image(label="disparity (near = red, far = blue)", format="png", interactive=False,
                                elem_id="disparity_image")
            conf_img = gr.Image(label="confidence (high = red; models that compute one)", format="png",
                                interactive=False, elem_id="confidence_image")
            mono_img = gr.Image(label="monocular branch, aligned to the disparity (same colours)", format="png",
                                interactive=False, elem_id="mono_image")
        cloud = gr.Model3D(label="point cloud (drag to turn)", display_mode="point_cloud",
                           elem_id="point_cloud", height=420)
        files = gr.File(label="downloads", file_count="multiple", interactive=False, elem_id="downloads")
        go.click(run, inputs=[left, right, spec, iters, focal, baseline, runtime_box],
                 outputs=[disp_img, conf_img, mono_img, cloud, files, status])
    return demo
