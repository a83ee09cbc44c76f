"""The varied procedural scenes the default model is trained on (monsterpp.data.scenes.rich)."""

import numpy as np
import pytest

from monsterpp.data.scenes import (RichSyntheticStereo, make_rich_stereo_scene, photo_library, random_raster_texture,
                                   render_rich_pair)
from monsterpp.data.scenes.geometry import groups_by_id
from monsterpp.data.scenes.photometric import CameraEffects, apply_camera_effects, sample_camera_effects
from monsterpp.data.scenes.rich import Material
from monsterpp.data.scenes.textures import RasterTexture, noise_field


@pytest.mark.parametrize("layout", ["floating", "ground", "room"])
def test_exact_disparity_photo_consistency_without_gloss(layout):
    """Left and right views agree at x - d where the right camera sees the same point, for
    view-independent (matte) surfaces: the ground truth is the geometry the views were rendered from."""
    sc = make_rich_stereo_scene(96, 176, seed=5, layout=layout, n_objects=8)
    sc.materials = [Material() for _ in sc.materials]       # matte: shading identical in both views
    r = sc.render_pair()
    d = r["disp"]
    assert r["valid"].all() and d.dtype == np.float32 and (d >= 0).all()
    ys, xs = np.nonzero(r["nocc"] & (d > 0))
    assert len(ys) > 0.3 * d.size
    xr = xs - d[ys, xs].astype(np.float64)
    lf = sc.shade_view("left", xs.astype(np.float64), ys.astype(np.float64))
    rf = sc.shade_view("right", xr, ys.astype(np.float64))
    # texture filtering follows the footprint, whose incidence-angle part differs between the views
    # on slanted surfaces (as in a real camera): nearly all pixels still agree within 2 grey levels
    assert np.median(np.abs(lf - rf)) < 0.5 and np.mean(np.abs(lf - rf).max(1) < 2.0) > 0.9
    # with point-sampled textures the same surface point has exactly the same colour in both views
    sc.filter_textures = False
    lf = sc.shade_view("left", xs.astype(np.float64), ys.astype(np.float64))
    rf = sc.shade_view("right", xr, ys.astype(np.float64))
    assert np.abs(lf - rf).max() < 0.05
    # occluded pixels: the right ray at x - d hits something nearer (or leaves the image)
    yo, xo = np.nonzero(r["occ"] & (np.arange(176)[None] - d > 1))
    if len(yo):
        zr, _, _, _ = sc.cast(sc.right_camera, xo - d[yo, xo].astype(np.float64), yo.astype(np.float64))
        zl = np.where(r["depth"][yo, xo] > 0, r["depth"][yo, xo], np.inf)
        assert (zr < zl * (1 - 1e-6)).all()


def test_sky_is_at_infinity():
    for seed in range(40):
        sc = make_rich_stereo_scene(64, 128, seed=seed, layout="ground")
        if sc.sky:
            break
    else:
        pytest.fail("no sky in 40 ground scenes")
    r = sc.render_pair()
    sky = r["depth"] == 0
    assert sky.any() and (r["disp"][sky] == 0).all() and r["valid"][sky].all()
    # the sky looks the same in both views at the same pixel (a direction, not a place)
    ys, xs = np.nonzero(sky & r["nocc"])
    lf = sc.shade_view("left", xs.astype(float), ys.astype(float))
    rf = sc.shade_view("right", xs.astype(float), ys.astype(float))
    assert np.abs(lf - rf).max() < 1e-3
    # the ground below the horizon: disparity grows towards the bottom rows
    col = r["disp"][:, 64]
    assert col[-1] > col[40] >= 0


def test_scenes_are_varied_and_deterministic():
    a = render_rich_pair(64, 112, seed=3)
    b = render_rich_pair(64, 112, seed=3)
    for k in ("left", "right", "disp", "occ"):
        np.testing.assert_array_equal(a[k], b[k])
    layouts, ranges = set(), []
    for s in range(12):
        r = render_rich_pair(64, 112, seed=100 + s, effects=0.0)
        layouts.add(r["layout"])
        ranges.append(r["disp"].max())
    assert layouts == {"floating", "ground", "room"}
    assert min(ranges) < 40 and max(ranges) > 60          # disparity ranges differ by scene
    big = render_rich_pair(96, 512, seed=7, max_disp=300.0, effects=0.0)
    assert big["disp"].max() > 200                        # up to a few hundred pixels


def test_camera_effects_differ_between_views_but_not_geometry():
    rng = np.random.default_rng(0)
    img = np.full((32, 48, 3), 120.0, np.float32)
    dark = apply_camera_effects(img, CameraEffects(gain=0.5), rng)
    assert abs(dark.mean() - 60) < 1.5
    noisy = apply_camera_effects(img, CameraEffects(read_noise=5.0), rng)
    assert 3.5 < noisy.astype(float).std() < 6.5
    vig = apply_camera_effects(img, CameraEffects(vignetting=0.4), rng)
    assert vig[16, 24].mean() > vig[0, 0].mean() + 20
    edge = np.zeros((16, 32, 3), np.float32)
    edge[:, 16:] = 255
    blurred = apply_camera_effects(edge, CameraEffects(blur_sigma=1.5), rng).astype(float)
    assert 20 < blurred[8, 15].mean() < 235                # the step is no longer sharp
    differs = 0
    for s in range(20):
        fl, fr = sample_camera_effects(np.random.default_rng(s))
        differs += fl.gain != fr.gain
    assert differs >= 5                                    # exposure differences between the views happen
    a = render_rich_pair(48, 96, seed=9, effects=1.0)
    b = render_rich_pair(48, 96, seed=9, effects=0.0)
    np.testing.assert_array_equal(a["disp"], b["disp"])


def test_photo_library_never_holds_the_held_out_middlebury_pair():
    photos = photo_library()
    pytest.importorskip("skimage")
    import os
    import skimage
    from PIL import Image
    assert len(photos) >= 10
    moto = np.asarray(Image.open(os.path.join(os.path.dirname(skimage.__file__), "data", "motorcycle_left.png"))
                      .convert("RGB"), np.float32)
    for p in photos:
        assert p.shape[:2] != moto.shape[:2] or not np.allclose(p, moto)
    assert all(p.dtype == np.float32 and p.ndim == 3 and p.shape[2] == 3 for p in photos)


def test_mip_mapping_filters_minified_textures():
    rng = np.random.default_rng(1)
    tex = RasterTexture(np.where(np.indices((64, 64)).sum(0)[..., None] % 2 == 0, 255.0, 0.0).astype(np.float32)
                        .repeat(3, 2))
    u = np.arange(1000.0)                                   # on texel centres: the raw checker
    v = np.zeros_like(u)
    plain = tex(u, v)
    filtered = tex(u, v, footprint=np.full_like(u, 8.0))   # 8 texels per pixel: a far, minified surface
    assert plain.std() > 60 and filtered.std() < 0.2 * plain.std()
    assert abs(filtered.mean() - 127.5) < 10               # the average colour survives
    same = tex(u, v, footprint=np.full_like(u, 0.5))       # magnified: the base level
    np.testing.assert_allclose(same, plain, atol=1e-3)
    t = random_raster_texture(rng, "pattern")
    assert t(np.arange(10.0), np.zeros(10)).shape == (10, 3)


def test_noise_bank_is_deterministic_in_the_caller_rng():
    a = noise_field(np.random.default_rng(4), 2.0, channels=2)
    b = noise_field(np.random.default_rng(4), 2.0, channels=2)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (256, 256, 2) and abs(a.std() - 1) < 0.05


def test_groups_by_id():
    sid = np.array([2, -1, 0, 2, 0, 5, -1])
    got = {i: sorted(idx.tolist()) for i, idx in groups_by_id(sid)}
    assert got == {0: [2, 4], 2: [0, 3], 5: [5]}


def test_dataset_sizes_vary_and_registry():
    from monsterpp.data.datasets import build_dataset
    ds = build_dataset("synthetic_rich", "ignored", length=6, height=(64, 96), width=(96, 192), seed=3,
                       max_disp=(8, 40))
    assert isinstance(ds, RichSyntheticStereo) and len(ds) == 6
    shapes = set()
    for i in range(6):
        s = ds[i]
        h, w = s["left"].shape[:2]
        assert 64 <= h <= 96 and 96 <= w <= 192 and h % 8 == 0 and w % 8 == 0
        assert s["disp"].shape == (h, w) and s["valid"].dtype == bool and s["disp"].max() <= 40.0 * 1.5
        shapes.add((h, w))
    assert len(shapes) > 1
    np.testing.assert_array_equal(ds[2]["left"], ds[2]["left"])
