#!/usr/bin/env python3
"""Generate the shipped sample stereo pair: assets/sample/{left.png,right.png,disp_gt.pfm}.

A layered scene: a slanted background plane and three fronto-parallel shapes in front of it, every
surface covered by a fractal value-noise texture fixed to the surface. Each view samples the textures at
exact (sub-pixel) surface coordinates, so the pair is a true rectified stereo pair with a known left-view
disparity, occlusions included. Deterministic: the same numpy gives the same bytes.

    python scripts/make_sample_pair.py [--out assets/sample]
"""

from __future__ import annotations

import argparse
import os
from typing import Callable, List, Tuple

import numpy as np

HEIGHT, WIDTH = 256, 512
SEED = 20240613


class ValueNoise:
    """Smooth random texture defined at continuous coordinates: octaves of bilinear-smoothstep lattice noise."""

    def __init__(self, rng: np.random.Generator, cells: Tuple[float, ...] = (2.0, 4.0, 9.0, 23.0)) -> None:
        self.cells = cells
        # Lattices cover x in [-128, WIDTH + 128) so right-view lookups beyond the left frame stay textured.
        self.tables = [rng.random((int((HEIGHT + 256) / c) + 3, int((WIDTH + 256) / c) + 3, 3)) for c in cells]

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros(x.shape + (3,))
        total = 0.0
        for cell, table in zip(self.cells, self.tables):
            gx, gy = (x + 128.0) / cell, (y + 128.0) / cell
            x0, y0 = np.floor(gx).astype(int), np.floor(gy).astype(int)
            tx, ty = gx - x0, gy - y0
            tx, ty = (tx * tx * (3 - 2 * tx))[..., None], (ty * ty * (3 - 2 * ty))[..., None]
            top = table[y0, x0] * (1 - tx) + table[y0, x0 + 1] * tx
            bottom = table[y0 + 1, x0] * (1 - tx) + table[y0 + 1, x0 + 1] * tx
            weight = cell**0.5  # coarser octaves a little stronger, fine ones still give matchable detail
            out += weight * (top * (1 - ty) + bottom * ty)
            total += weight
        return out / total


class Layer:
    """A surface with disparity ``a + b * x_left + c * y``, a mask in left-view coordinates and a texture."""

    def __init__(self, a: float, b: float, c: float, mask: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 texture: ValueNoise, tint: Tuple[float, float, float]) -> None:
        self.a, self.b, self.c, self.mask, self.texture = a, b, c, mask, texture
        self.tint = np.array(tint)

    def disparity(self, x_left: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a + self.b * x_left + self.c * y

    def left_x_from_right(self, x_right: np.ndarray, y: np.ndarray) -> np.ndarray:
        # x_left = x_right + d(x_left, y), solved for x_left (the surfaces are planar).
        return (x_right + self.a + self.c * y) / (1.0 - self.b)

    def colour(self, x_left: np.ndarray, y: np.ndarray) -> np.ndarray:
        noise = self.texture(x_left, y)
        return 255.0 * np.clip(0.35 * self.tint + 0.75 * noise - 0.1, 0.0, 1.0)


def make_scene(seed: int = SEED) -> List[Layer]:
    """Layers from back to front."""
    rng = np.random.default_rng(seed)
    everywhere = lambda x, y: np.ones(np.broadcast(x, y).shape, dtype=bool)  # noqa: E731
    disk = lambda x, y: (x - 150.0) ** 2 + (y - 125.0) ** 2 < 55.0**2  # noqa: E731
    box = lambda x, y: (x >= 290) & (x < 420) & (y >= 35) & (y < 140)  # noqa: E731
    ellipse = lambda x, y: ((x - 370.0) / 75.0) ** 2 + ((y - 185.0) / 42.0) ** 2 < 1.0  # noqa: E731
    return [
        Layer(6.0, 4.0 / WIDTH, 14.0 / HEIGHT, everywhere, ValueNoise(rng), (0.3, 0.5, 0.8)),
        Layer(24.0, 0.0, 0.0, box, ValueNoise(rng), (0.9, 0.6, 0.2)),
        Layer(36.0, 0.0, 0.0, disk, ValueNoise(rng), (0.8, 0.2, 0.3)),
        Layer(48.0, 0.0, 0.0, ellipse, ValueNoise(rng), (0.3, 0.8, 0.3)),
    ]


def render(seed: int = SEED) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(left uint8 (H, W, 3), right uint8 (H, W, 3), left-view disparity float32 (H, W))``."""
    layers = make_scene(seed)
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    left = np.zeros((HEIGHT, WIDTH, 3))
    right = np.zeros((HEIGHT, WIDTH, 3))
    disp = np.zeros((HEIGHT, WIDTH))
    for layer in layers:  # back to front: nearer layers paint over farther ones
        covered = layer.mask(x, y)
        left[covered] = layer.colour(x[covered], y[covered])
        disp[covered] = layer.disparity(x[covered], y[covered])
        x_left = layer.left_x_from_right(x, y)
        seen = layer.mask(x_left, y)
        right[seen] = layer.colour(x_left[seen], y[seen])
    as_u8 = lambda img: np.rint(img).clip(0, 255).astype(np.uint8)  # noqa: E731
    return as_u8(left), as_u8(right), disp.astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    parser.add_argument("--out", default=os.path.join(root, "assets", "sample"))
    args = parser.parse_args()
    from monsterpp.io.formats import write_image, write_pfm

    left, right, disp = render()
    os.makedirs(args.out, exist_ok=True)
    write_image(os.path.join(args.out, "left.png"), left)
    write_image(os.path.join(args.out, "right.png"), right)
    write_pfm(os.path.join(args.out, "disp_gt.pfm"), disp)
    print(f"wrote {args.out}/left.png, right.png, disp_gt.pfm ({HEIGHT}x{WIDTH}, disparity "
          f"{disp.min():.1f}..{disp.max():.1f} px)")


if __name__ == "__main__":
    main()
