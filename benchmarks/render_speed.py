"""Speed of :func:`hecal.fakes.render.render_view` against a plain homography warp, in one process.

For 30 random views (``random_views``, 0.3..0.6 m, tilt up to 35 degrees, the board centred) of a
7x5 ChArUco board (40 mm squares), at 1280x800 and 1920x1080 with a distorting lens
(k1 = -0.25, k2 = 0.08, p1 = 1e-3, p2 = -5e-4), supersample 2, prints: the first frame (which
builds the cached undistorted ray grid), the mean of the other 29, and the mean time of
``cv2.warpPerspective`` of the same texture with the pinhole homography of the same views (which
ignores the distortion: the baseline a renderer without a lens model would pay), with the ratio.
Run: ``python benchmarks/render_speed.py [--frames 30] [--supersample 2]``.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from hecal.fakes import render
from hecal.fakes.synthetic import random_views
from hecal.geometry.se3 import invert, make_transform
from hecal.vision.drawing import texture_image
from hecal.vision.targets import TargetSpec

DIST = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
CAMERAS = {  # (width, height): camera matrix with a ~70 degree horizontal field of view
    (1280, 800): np.array([[900.0, 0, 639.5], [0, 900.0, 399.5], [0, 0, 1]]),
    (1920, 1080): np.array([[1350.0, 0, 959.5], [0, 1350.0, 539.5], [0, 0, 1]]),
}


def texel2image_homography(target2cam, camera_matrix, corner_xy, pixels_per_m) -> np.ndarray:
    """Pinhole homography from texture pixel coordinates to image pixel coordinates."""
    plane2cam = target2cam[:3, [0, 1, 3]]
    texel2plane = np.array([[1 / pixels_per_m, 0, corner_xy[0] + 0.5 / pixels_per_m],
                            [0, 1 / pixels_per_m, corner_xy[1] + 0.5 / pixels_per_m],
                            [0, 0, 1]])
    return camera_matrix @ plane2cam @ texel2plane


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--supersample", type=int, default=2)
    args = parser.parse_args()
    target = TargetSpec(type="charuco", columns=7, rows=5, square_size_m=0.04, marker_size_m=0.03)
    centre = make_transform(np.eye(3), -target.object_points.mean(axis=0))
    views = [invert(c2t) @ centre for c2t in random_views(args.frames, rng=0)]
    print(f"{'image':>10} {'first ms':>9} {'rest ms':>8} {'warp ms':>8} {'x warp':>7} {'30 frames s':>12}")
    for size, camera_matrix in CAMERAS.items():
        render.clear_caches()
        times = []
        for target2cam in views:
            start = time.perf_counter()
            render.render_view(target, target2cam, camera_matrix, DIST, size, supersample=args.supersample)
            times.append(time.perf_counter() - start)
        grid = render.ray_grid(camera_matrix, DIST, size, args.supersample)
        warps = []
        for target2cam in views:
            ppm = render.texture_pixels_per_m(target, target2cam, grid)
            texture, corner_xy = texture_image(target, ppm)
            homography = texel2image_homography(target2cam, camera_matrix, corner_xy, ppm)
            start = time.perf_counter()
            cv2.warpPerspective(texture, homography, size, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=128)
            warps.append(time.perf_counter() - start)
        rest, warp = float(np.mean(times[1:])), float(np.mean(warps))
        label = f"{size[0]}x{size[1]}"
        print(f"{label:>10} {times[0] * 1e3:>9.0f} {rest * 1e3:>8.1f} {warp * 1e3:>8.1f} {rest / warp:>7.1f} "
              f"{sum(times):>12.2f}")


if __name__ == "__main__":
    main()
