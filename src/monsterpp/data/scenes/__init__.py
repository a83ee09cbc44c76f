"""Procedural stereo and multi-view scenes with exact ground truth (no downloads needed).

A scene is a set of textured surfaces (bounded or unbounded planes, vertical cylinders) in
3-D. Each view is rendered by casting one ray per pixel and keeping the nearest hit (a
z-buffer over analytic ray/surface intersections), so occlusions are real and depth is exact
to float64 precision. A surface's colour is a function of its own surface coordinates
``(u, v)`` only, so a 3-D point has the same colour in every view: for a left pixel that the
right camera also sees, the right view evaluated at ``x - disp`` is the left colour up to
float rounding (``StereoScene.shade_at`` evaluates a view at continuous pixel positions).
No lighting, no anti-aliasing (point sampling; textures are band-limited to >= ~4 px).

Conventions: pixel centres at integer coordinates (column ``x``, row ``y``); camera axes x
right, y down, z forward; ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``; poses are world-to-camera
``[R | t]``. The stereo rig is rectified: the left camera is the world frame, the right camera
sits at ``(B, 0, 0)``; a left pixel at depth ``Z`` has disparity ``d = f B / Z`` and appears in
the right view at ``x - d`` on the same row.

* :func:`render_stereo_pair` -> ``left, right`` uint8, ``disp`` float32 (left view, exact),
  ``valid``, ``occ`` (left pixels that the right camera does not see: hidden behind a nearer
  surface or outside the right image), ``nocc = valid & ~occ``.
* :class:`SyntheticStereo` -> a dataset of such pairs with the sample-dict interface of
  :mod:`monsterpp.data.datasets` (registered there as ``"synthetic"``).
* :func:`render_night_pair` / :func:`render_night_sequence` -> a second stereo domain the default never
  saw in training (lamp-lit night streets: glossy and dark materials, falloff lighting, vignetting,
  sensor noise), unlabelled for adaptation and labelled for scoring it (:mod:`.night`).
* :func:`render_multiview_scene` -> posed views of a 3-D scene (ground, walls, boxes, pillars)
  for multi-view stereo: images, exact per-view depth, ``K``, world-to-camera poses.
"""

from .geometry import Camera, Cylinder, Plane, Scene, Shape, Sphere, Surface
from .multiview import look_at, make_multiview_scene, render_multiview_scene
from .rich import (RichStereoScene, RichSyntheticStereo, RichSyntheticStereoDataset, make_rich_stereo_scene,
                   render_rich_pair)
from .night import NIGHT_LAYOUTS, NightStereoScene, make_night_scene, render_night_pair, render_night_sequence
from .stereo import StereoScene, SyntheticStereo, SyntheticStereoDataset, make_stereo_scene, render_stereo_pair
from .textures import RasterTexture, Texture, photo_library, random_raster_texture, random_texture

__all__ = [
    "Texture", "Shape", "Plane", "Cylinder", "Sphere", "Surface", "Camera", "Scene", "StereoScene", "random_texture",
    "make_stereo_scene", "render_stereo_pair", "SyntheticStereo", "SyntheticStereoDataset",
    "make_multiview_scene", "render_multiview_scene", "look_at", "RasterTexture", "photo_library",
    "random_raster_texture", "RichStereoScene", "RichSyntheticStereo", "RichSyntheticStereoDataset", "make_rich_stereo_scene", "render_rich_pair",
    "NightStereoScene", "make_night_scene", "render_night_pair", "render_night_sequence", "NIGHT_LAYOUTS",
]
