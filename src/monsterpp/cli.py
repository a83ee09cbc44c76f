"""The ``monsterpp`` command line.

``predict`` lives here. Other subcommands come from other subpackages through one small contract: a
module listed in :data:`SUBCOMMAND_MODULES` defines ``add_parser(subparsers) -> None``, which adds its
parser(s) to the ``argparse`` subparsers object and sets ``func=`` (a callable taking the parsed
namespace and returning an exit code) with ``set_defaults``. Modules that do not exist yet are skipped;
one whose own dependencies are missing becomes a placeholder that says what to install.

Errors a user can fix (the package's own :class:`~monsterpp.errors.MonsterError`, ``OSError``,
``ValueError``) print one line, ``monsterpp: error: ...``, and exit with status 2; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from monsterpp.errors import CheckpointError, InputError, MonsterError
from monsterpp.argtypes import finite_float as _finite_float, positive_float as _positive_float
from monsterpp.argtypes import positive_int as _positive_int

__all__ = ["main", "build_parser", "load_cli_model", "SUBCOMMAND_MODULES", "WEIGHTS_ENV"]

SUBCOMMAND_MODULES: Dict[str, str] = {
    "demo": "monsterpp.demo",
    "evaluate": "monsterpp.eval.cli",
    "export": "monsterpp.export.cli",
    "mvs": "monsterpp.mvs.cli",
    "train": "monsterpp.train.cli",
    "app": "monsterpp.app.cli",
    "weights": "monsterpp.weights.cli",
}
WEIGHTS_ENV = "MONSTERPP_WEIGHTS"
WEIGHTS_HELP = ("checkpoint file, or a registered name: default (the embedded model), Mix_all_large, KITTI_large, "
                "ETH3D_large, Middlebury_large, Zero_shot, KITTI_2012, KITTI_2015 (downloaded into the Hugging "
                "Face cache on first use; monsterpp weights list)")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff", ".webp")


def _load_model(weights: str, *, device: Any, max_disp: Optional[int]) -> Any:
    """The one place the CLI builds a model (tests replace this function with a fake)."""
    from monsterpp.models.factory import load_model

    return load_model(weights, device=device, max_disp=max_disp)


# ---------------------------------------------------------------------------------------- inputs
def _has_glob(spec: str) -> bool:
    return any(c in spec for c in "*?[")


def _expand(spec: str, flag: str) -> Tuple[List[str], str]:
    """Files named by ``--left``/``--right``: one file, a folder's images, or a glob; sorted, with the kind."""
    if os.path.isdir(spec):
        files = [os.path.join(spec, n) for n in os.listdir(spec) if n.lower().endswith(IMAGE_EXTENSIONS)]
        kind = "folder"
    elif os.path.isfile(spec):
        return [spec], "file"
    elif _has_glob(spec):
        import glob

        files = glob.glob(spec, recursive=True)
        kind = "glob"
    else:
        raise FileNotFoundError(f"{flag} {spec}: no such file or folder")
    files = sorted(p for p in files if os.path.isfile(p))
    if not files:
        raise InputError(f"{flag} {spec} matches no image files")
    return files, kind


def _output_names(lefts: Sequence[str]) -> List[str]:
    """Output names from the left paths: the stem, keeping subfolders below the common folder (so the
    Middlebury layout ``*/im0.png`` gives ``SCENE/im0`` rather than one ``im0`` written over and over)."""
    if len(lefts) == 1:
        return [os.path.splitext(os.path.basename(lefts[0]))[0]]
    base = os.path.commonpath([os.path.dirname(os.path.abspath(p)) for p in lefts])
    names = [os.path.splitext(os.path.relpath(os.path.abspath(p), base))[0] for p in lefts]
    seen: Dict[str, str] = {}
    for name, path in zip(names, lefts):
        if name in seen:
            raise InputError(f"{seen[name]} and {path} would both be written as '{name}'; rename one of them")
        seen[name] = path
    return names


def pair_inputs(left: str, right: str) -> List[Tuple[str, str, str]]:
    """Resolve ``--left``/``--right`` into ``(name, left_path, right_path)`` triples.

    Two folders are paired by file name (KITTI's ``image_2``/``image_3`` layout); anything else
    (globs, a folder and a glob) is paired in sorted order.
    """
    lefts, lkind = _expand(left, "--left")
    rights, rkind = _expand(right, "--right")
    if lkind == "folder" and rkind == "folder":
        by_name = {os.path.basename(p): p for p in rights}
        left_names = {os.path.basename(p) for p in lefts}
        only_left = sorted(left_names - set(by_name))
        only_right = sorted(set(by_name) - left_names)
        if only_left or only_right:
            example, where = (only_left[0], left) if only_left else (only_right[0], right)
            raise InputError(
                f"--left {left} and --right {right} must hold the same file names, but {example} is only in {where}"
            )
        rights = [by_name[os.path.basename(p)] for p in lefts]
    elif len(lefts) != len(rights):
        raise InputError(
            f"--left matches {len(lefts)} images but --right matches {len(rights)}; "
            "pairs are matched in sorted order, so the counts must agree"
        )
    return list(zip(_output_names(lefts), lefts, rights))


def _resolve_device(name: str) -> Any:
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise InputError(f"unknown --device {name!r}; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"--device {name} was requested, but this PyTorch build sees no CUDA GPU")
    return device


def load_cli_model(weights: Optional[str], *, device: Any, max_disp: Optional[int]) -> Any:
    """The model for a command's ``--weights``: a file or a registered name; without one, ``$MONSTERPP_WEIGHTS``,
    else the embedded default. Errors name the file."""
    from monsterpp.weights import resolve_weights

    spec = weights or os.environ.get(WEIGHTS_ENV) or "default"
    path = str(resolve_weights(spec))
    try:
        return _load_model(path, device=device, max_disp=max_disp)
    except CheckpointError as e:
        if path in str(e):
            raise
        raise CheckpointError(f"checkpoint {path} does not fit: {e}") from e


# --------------------------------------------------------------------------------------- predict
def _load_weights(args: argparse.Namespace, device: Any) -> Any:
    """The model named by ``--weights`` / ``$MONSTERPP_WEIGHTS`` / the embedded default (see :func:`load_cli_model`)."""
    return load_cli_model(args.weights, device=device, max_disp=args.max_disp)


def _cmd_predict(args: argparse.Namespace) -> int:
    if args.video:
        if args.left or args.right:
            raise InputError("give either --video or --left/--right, not both")
        return _cmd_predict_video(args)
    if not (args.left and args.right):
        raise InputError("predict needs --left and --right (images, folders or globs), or --video")
    if args.side_by_side or args.warm_start or args.disp_range or args.save_frames or args.fps:
        raise InputError("--side-by-side, --warm-start, --disp-range, --save-frames and --fps apply to --video only")
    import numpy as np
    from tqdm import tqdm

    from monsterpp.data.formats import atomic_write, write_image, write_kitti_disparity, write_pfm
    from monsterpp.inference import predict
    from monsterpp.viz import colorize_disparity

    from monsterpp.camera.outputs import PredictExtras

    # Confidence, depth, point clouds, rectification: None unless one of their options is given.
    extras = PredictExtras.from_args(args)
    device = _resolve_device(args.device)
    pairs = pair_inputs(args.left, args.right)
    inputs = {os.path.abspath(p) for _, lp, rp in pairs for p in (lp, rp)}
    for name, _, _ in pairs:
        for suffix in (".pfm", ".png", "_color.png", ".npy") + (extras.suffixes if extras else ()):
            target = os.path.abspath(os.path.join(args.out, name + suffix))
            if target in inputs:
                raise InputError(f"writing {target} would overwrite an input image; choose another --out")

    model = _load_weights(args, device)
    if extras is not None:
        extras.bind(model, args.max_disp)
    bar = tqdm(pairs, unit="pair", file=sys.stderr, disable=True if len(pairs) == 1 else None)
    for name, left, right in bar:
        stem = os.path.join(args.out, name)
        try:
            kw = dict(iters=args.iters, max_disp=args.max_disp, device=device, precision=args.precision,
                      max_memory=args.max_memory, strip_rows=args.strip_rows)
            if extras is None:
                disp = predict(model, left, right, **kw)
            else:
                disp = extras.run(name, left, right, stem, **kw)
        except InputError as e:
            if left in str(e) or right in str(e):
                raise
            raise InputError(f"{left} and {right}: {e}") from e
        os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
        write_pfm(stem + ".pfm", disp)
        write_kitti_disparity(stem + ".png", disp)
        if not args.no_color:
            write_image(stem + "_color.png", colorize_disparity(disp))
        if args.save_npy:
            with atomic_write(stem + ".npy") as f:
                np.save(f, disp)
    print(f"monsterpp: wrote {len(pairs)} disparity map{'s' if len(pairs) != 1 else ''} to {args.out}")
    return 0


def _cmd_predict_video(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from monsterpp.video import open_stereo_source, predict_video

    if len(args.video) > 2:
        raise InputError(f"--video takes one side-by-side video or two (left, right), got {len(args.video)} paths")
    if args.strip_rows is not None:
        raise InputError("--strip-rows applies to image pairs; for a video give --max-memory (strips chosen per frame)")
    if args.save_npy or args.no_color:
        raise InputError("--save-npy and --no-color apply to image pairs; a video run writes a colour video "
                         "(and PFM frames with --save-frames)")
    device = _resolve_device(args.device)
    source = open_stereo_source(args.video[0], args.video[1] if len(args.video) > 1 else None,
                                side_by_side=args.side_by_side)
    out_video = os.path.join(args.out, source.name + "_disp.mp4")
    if os.path.abspath(out_video) in {os.path.abspath(p) for p in args.video}:
        raise InputError(f"writing {out_video} would overwrite an input video; choose another --out")
    frames_dir = os.path.join(args.out, source.name + "_frames") if args.save_frames else None
    model = _load_weights(args, device)
    with tqdm(total=len(source), unit="frame", file=sys.stderr, disable=None) as bar:
        result = predict_video(model, source, out_video, iters=args.iters, max_disp=args.max_disp, device=device,
                               warm_start=args.warm_start, disp_range=args.disp_range, frames_dir=frames_dir,
                               fps=args.fps, progress=lambda n: bar.update(1), precision=args.precision,
                               max_memory=args.max_memory)
    lo, hi = result.disp_range
    extra = f" and {result.frames} PFM frames to {frames_dir}" if frames_dir else ""
    print(f"monsterpp: wrote {result.frames} frames ({result.fps:g} fps, colour range {lo:.2f}..{hi:.2f} px, "
          f"reuse it with --disp-range {lo:.2f} {hi:.2f}) to {result.path}{extra}")
    return 0


def _memory_size(text: str) -> int:
    from monsterpp.tiling import parse_memory

    try:
        return parse_memory(text)
    except InputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_precision_argument(p: argparse.ArgumentParser) -> None:
    """``--precision {fp32,bf16}`` (shared by predict and demo)."""
    from monsterpp.precision import PRECISIONS

    p.add_argument("--precision", choices=PRECISIONS, default="fp32",
                   help="fp32 (default) or bf16: bfloat16 autocast with channels-last layouts, several times "
                        "faster on CPUs with AMX, disparity within a fraction of a pixel of fp32")


def _add_predict(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "predict",
        help="estimate disparity for rectified stereo pairs",
        description="Estimate left-view disparity. For each pair, writes NAME.pfm (float disparity), "
        "NAME.png (16-bit, disparity*256, KITTI convention) and NAME_color.png under --out. With --video, "
        "writes NAME_disp.mp4 (colour, one fixed scale) and with --save-frames NAME_frames/000000.pfm, ...",
    )
    p.add_argument("--weights", metavar="W",
                   help=f"{WEIGHTS_HELP}; default: ${WEIGHTS_ENV}, else the embedded default model")
    p.add_argument("--left", metavar="L", help="left image, folder of images, or glob")
    p.add_argument("--right", metavar="R", help="right image, folder of images, or glob")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    p.add_argument("--iters", type=_positive_int, metavar="N", help="refinement iterations (default: the model's)")
    p.add_argument("--max-disp", type=_positive_int, metavar="D", help="maximum disparity (default: the model's)")
    p.add_argument("--device", default="auto", help="auto (default: cuda if available), cpu, cuda, cuda:N")
    add_precision_argument(p)
    p.add_argument("--max-memory", type=_memory_size, metavar="SIZE",
                   help="peak memory budget (runtime + weights + working memory, e.g. 8G or 512M): larger "
                        "pairs run as overlapping full-width row strips that fit it (results close to, not "
                        "identical with, one whole-image pass; README, 'High resolution')")
    p.add_argument("--strip-rows", type=_positive_int, metavar="N",
                   help="run in row strips of N rows (a multiple of 32, at least 64), 64 rows shared by "
                        "neighbours; overrides --max-memory")
    p.add_argument("--no-color", action="store_true", help="do not write NAME_color.png")
    p.add_argument("--save-npy", action="store_true", help="also write NAME.npy (float32 disparity)")
    v = p.add_argument_group("video", "stereo video or image sequences (needs PyAV: pip install av)")
    v.add_argument("--video", nargs="+", metavar="V",
                   help="left and right videos, or two image folders/globs (a sequence), or one video with "
                   "--side-by-side")
    v.add_argument("--side-by-side", action="store_true", help="one video with the left view in its left half")
    v.add_argument("--warm-start", action="store_true",
                   help="start each frame from the previous frame's disparity (faster convergence, less flicker)")
    v.add_argument("--disp-range", nargs=2, type=_finite_float, metavar=("MIN", "MAX"),
                   help="colour scale in pixels, the same for every frame (default: from the first frame)")
    v.add_argument("--save-frames", action="store_true", help="also write every frame's disparity as PFM")
    v.add_argument("--fps", type=_positive_float, help="output frame rate (default: the input's; 10 for images)")
    from monsterpp.camera.outputs import add_arguments

    add_arguments(p)
    p.set_defaults(func=_cmd_predict)


# ------------------------------------------------------------------------------- plugins and main
def _placeholder(name: str, missing: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise MonsterError(
            f"monsterpp {name} needs the Python module '{missing}', which is not installed; "
            "install the extras with: pip install -e '.[dev,export,eval,train,video,app]'"
        )

    return run


def _add_plugins(subparsers: Any) -> None:
    for name, module_name in SUBCOMMAND_MODULES.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name and (module_name == e.name or module_name.startswith(e.name + ".")):
                continue  # the subcommand has not been written yet
            p = subparsers.add_parser(name, help=f"(unavailable: needs {e.name})")
            p.set_defaults(func=_placeholder(name, str(e.name)), takes_any_arguments=True)
            continue
        module.add_parser(subparsers)


def build_parser() -> argparse.ArgumentParser:
    from monsterpp import __version__

    parser = argparse.ArgumentParser(prog="monsterpp", description="MonSter++ stereo matching.")
    parser.add_argument("--version", action="version", version=f"monsterpp {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_predict(subparsers)
    _add_plugins(subparsers)
    return parser


def _show_info_messages() -> None:
    """The library's INFO log lines (e.g. that a pair runs in strips) as ``monsterpp: ...`` on stderr."""
    import logging

    logger = logging.getLogger("monsterpp")
    if not logger.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("monsterpp: %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def _plain_warnings() -> None:
    """The library's advice warnings (:class:`~monsterpp.precision.SlowPrecisionWarning`) as one
    ``monsterpp: warning: ...`` line on stderr instead of Python's file-and-line format."""
    import warnings

    from monsterpp.precision import SlowPrecisionWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, SlowPrecisionWarning):
            print(f"monsterpp: warning: {message}", file=sys.stderr if file is None else file)
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line; returns the exit status (argparse usage errors exit with 2 themselves)."""
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown and not getattr(args, "takes_any_arguments", False):
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if argv is None:
        _show_info_messages()
        _plain_warnings()
    try:
        return int(args.func(args) or 0)
    except (MonsterError, OSError, ValueError) as e:
        message = " ".join(line.strip() for line in str(e).splitlines() if line.strip()) or type(e).__name__
        print(f"monsterpp: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("monsterpp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
