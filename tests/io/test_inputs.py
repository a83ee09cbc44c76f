"""monsterpp.io.inputs: files, folders and globs, how they pair, and errors that name the parameter."""

import os

import numpy as np
import pytest

from monsterpp.core.errors import InputError
from monsterpp.io.formats import write_image
from monsterpp.io.inputs import (IMAGE_EXTENSIONS, common_image_size, expand_images, is_image_spec, output_names,
                                 pair_inputs)


def _img(path, h=8, w=10):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_image(path, np.zeros((h, w, 3), np.uint8))


def test_specs_expand_sorted_and_pair_by_name_or_order(tmp_path):
    for name in ("b.png", "a.PNG", "c.pgm"):
        _img(tmp_path / "L" / name)
        _img(tmp_path / "R" / name)
    (tmp_path / "L" / "notes.txt").write_text("not an image")
    files, kind = expand_images(str(tmp_path / "L"))
    assert kind == "folder" and [os.path.basename(f) for f in files] == ["a.PNG", "b.png", "c.pgm"]
    assert ".pgm" in IMAGE_EXTENSIONS and is_image_spec(str(tmp_path / "L")) and is_image_spec("x/*.png")
    assert not is_image_spec("clip.mp4")
    pairs = pair_inputs(str(tmp_path / "L"), str(tmp_path / "R"))
    assert [(n, os.path.basename(lp), os.path.basename(rp)) for n, lp, rp in pairs] == [
        ("a", "a.PNG", "a.PNG"), ("b", "b.png", "b.png"), ("c", "c.pgm", "c.pgm")]
    assert common_image_size(pairs) == (8, 10)


def test_errors_name_the_parameter(tmp_path):
    _img(tmp_path / "a.png")
    with pytest.raises(FileNotFoundError, match=r"^`left` nope/l.png: no such file or folder$"):
        pair_inputs("nope/l.png", str(tmp_path / "a.png"))
    with pytest.raises(InputError, match=r"^`right` .*\*.jpg matches no image files$"):
        pair_inputs(str(tmp_path / "a.png"), str(tmp_path / "*.jpg"))
    _img(tmp_path / "b.png")
    with pytest.raises(InputError, match="`left` matches 1 images but `right` matches 2"):
        pair_inputs(str(tmp_path / "a.png"), str(tmp_path / "*.png"))
    with pytest.raises(InputError, match="would both be written as 'x'"):
        output_names([str(tmp_path / "p" / "x.png"), str(tmp_path / "p" / "x.jpg")])
    _img(tmp_path / "big.png", 9, 10)
    with pytest.raises(InputError, match="big.png is 9x10 .HxW. but .*a.png is 8x10"):
        common_image_size([("a", str(tmp_path / "a.png"), str(tmp_path / "big.png"))])


def test_output_names_keep_scene_folders(tmp_path):
    assert output_names(["/d/Adirondack/im0.png", "/d/Jadeplant/im0.png"]) == [
        os.path.join("Adirondack", "im0"), os.path.join("Jadeplant", "im0")]
    assert output_names(["/d/x/left.png"]) == ["left"]
