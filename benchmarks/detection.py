"""Detection speed and accuracy of hecal against the plain OpenCV calls, on the same rendered frames.

Part 1, for each target type at 1280 x 800 (fx = fy = 900 px), 1920 x 1080 (1350 px) and 2448 x 2048
(1721 px), lens
k1 = -0.25, k2 = 0.08, p1 = 1e-3, p2 = -5e-4: ``--frames`` random views (``random_views``: tilt up
to 35 deg, any roll, 0.4-0.6 m so the whole pattern is in view, the pattern centred), rendered
exactly (``render_view``, supersample 2). Per frame, the wall time of hecal's
``TargetDetector.detect`` + ``estimate_pose`` (accurate corners, and for chessboards and ChArUco also
``corners="fast"``: "hecal fast") and of the plain path:

* charuco: ``cv2.aruco.CharucoDetector(board).detectBoard(frame)`` + ``cv2.solvePnP``;
* chessboard: ``cv2.findChessboardCornersSB(frame, size)`` + ``cv2.solvePnP``;
* circle grids: ``cv2.findCirclesGrid(frame, size, flags)`` + ``cv2.solvePnP``;
* marker grids: ``cv2.aruco.ArucoDetector(dictionary).detectMarkers(frame)`` (OpenCV's defaults,
  which do not refine corners; ``plain+subpix`` adds ``CORNER_REFINE_SUBPIX``) + ``cv2.solvePnP``.

Times are the fastest of ``--repeats`` runs of each frame (hecal and plain interleaved, so load
from other processes hits both alike), then the median over the frames; "x" is plain / that row.
Accuracy: every detected feature against ``project_points`` of its object point (px, median and
95th percentile) and the pose against the rendered ``target2cam`` (rotation mrad, translation mm,
median and max). The chessboard and circle-grid calls may number a pattern from another corner
than the printed first one (plain OpenCV by its own rule; hecal only for a pattern that looks the
same turned, seen with a roll beyond 90 deg), or even mirrored (plain findCirclesGrid on a
symmetric grid, about half the views): the pixel figures are taken at the grid's best turn or
mirror, the pose figures at its best turn; "turned" counts frames numbered from another corner
(the pose, as returned, is that turn away from the printed target's) and "mirror" frames numbered
mirrored (no pose fits those: they are left out of the pose figures).

Part 2: ``--accuracy-views`` random ChArUco views at 1280 x 800 (``random_views`` defaults:
0.3-0.6 m, partly out of view at the closest), hecal's pose against the truth: RMS rotation
(mrad) and translation (mm) over the frames ``check_quality`` accepts, and how many it rejected
and why.

Part 3: where hecal's ChArUco time goes at 1920 x 1080 (the stages of ``TargetDetector``).

OpenCV parallelises the adaptive-threshold passes of its marker search over its threads, so the
plain path's three passes gain more from idle cores than hecal's one: ``--threads 1`` compares
the work done, the default what a machine with free cores sees.

Run: ``python benchmarks/detection.py [--frames 20] [--repeats 5] [--accuracy-views 200] [--threads N]
[--targets charuco,chessboard] [--parts 123]``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import cv2
import numpy as np

from hecal.errors import TargetNotFoundError
from hecal.fakes.render import project_points, render_view
from hecal.fakes.synthetic import random_views
from hecal.geometry.se3 import invert, make_transform, rotvec_from_matrix, transform_distance
from hecal.vision.detect import TargetDetector
from hecal.vision.pose import check_quality, estimate_pose
from hecal.vision.targets import TargetSpec

DIST = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
CAMERAS = {  # (width, height): camera matrix, f scaled with the width (~70 deg horizontal field)
    (1280, 800): np.array([[900.0, 0, 639.5], [0, 900.0, 399.5], [0, 0, 1]]),
    (1920, 1080): np.array([[1350.0, 0, 959.5], [0, 1350.0, 539.5], [0, 0, 1]]),
    (2448, 2048): np.array([[1721.25, 0, 1223.5], [0, 1721.25, 1023.5], [0, 0, 1]]),
}
#: Targets whose corners ``corners="fast"`` finds another way (part 1 adds a "hecal fast" row).
FAST_TARGETS = ("chessboard", "charuco")
TARGETS = {
    "charuco": TargetSpec(type="charuco", columns=7, rows=5, square_size_m=0.03, marker_size_m=0.022),
    "chessboard": TargetSpec(type="chessboard", columns=9, rows=6, square_size_m=0.025, margin_m=0.015),
    "circles": TargetSpec(type="circles", columns=7, rows=5, square_size_m=0.03, circle_diameter_m=0.015,
                          margin_m=0.015),
    "asymmetric-circles": TargetSpec(type="asymmetric-circles", columns=4, rows=11, square_size_m=0.03,
                                     circle_diameter_m=0.012, margin_m=0.015),
    "aruco-grid": TargetSpec(type="aruco-grid", columns=5, rows=4, marker_size_m=0.032, marker_separation_m=0.008,
                             dictionary="DICT_5X5_100"),
    "apriltag-grid": TargetSpec(type="apriltag-grid", columns=5, rows=4, marker_size_m=0.032,
                                marker_separation_m=0.008),
}


def centred_views(target: TargetSpec, n: int, rng, distance_m=(0.4, 0.6)) -> list[np.ndarray]:
    """``target2cam`` of ``random_views`` looking at the pattern's centre."""
    centre = make_transform(np.eye(3), -target.object_points.mean(axis=0))
    return [invert(c2t) @ centre for c2t in random_views(n, rng=rng, distance_m=distance_m)]


def grid_turns(target: TargetSpec) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """The numberings of a classic pattern's grid a detector may return: its turns (0 and 180 deg;
    90 and 270 too when square) and their mirrors (only 0 for marker targets, whose ids say which
    is which), as ``(order, target2turned)``: feature ``k`` of such a numbering is feature
    ``order[k]``, and ``target2cam @ target2turned`` is the pose a turned numbering implies (None
    for a mirror, which no pose explains)."""
    if target.is_aruco:
        return [(np.arange(target.feature_count), np.eye(4))]
    if target.type == "chessboard":
        grid = np.arange((target.columns - 1) * (target.rows - 1)).reshape(target.rows - 1, target.columns - 1)
    else:
        grid = np.arange(target.columns * target.rows).reshape(target.rows, target.columns)
    centre = target.object_points.mean(axis=0)

    def turned(angle):
        rotation = make_transform(rotation_z(angle), np.zeros(3))
        return make_transform(np.eye(3), centre) @ rotation @ make_transform(np.eye(3), -centre)

    turns = [(grid.ravel(), np.eye(4)), (grid[::-1, ::-1].ravel(), turned(np.pi))]
    if grid.shape[0] == grid.shape[1] and target.type != "asymmetric-circles":
        turns += [(np.rot90(grid, k).ravel(), turned(angle)) for k, angle in ((1, np.pi / 2), (3, -np.pi / 2))]
    if target.type == "asymmetric-circles":  # its mirrors are not grids of the same points
        return turns
    return turns + [(grid[::-1].ravel()[order], None) for order, _ in turns]


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Plain:
    """The plain OpenCV path for one target: ``run(frame)`` -> (ids, image points) or None."""

    def __init__(self, target: TargetSpec, subpix: bool = False):
        self.target = target
        if target.type == "charuco":
            self.charuco = cv2.aruco.CharucoDetector(target.board)
        elif target.is_aruco:
            params = cv2.aruco.DetectorParameters()
            if subpix:
                params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            self.aruco = cv2.aruco.ArucoDetector(target.aruco_dictionary, params)
            self.index = {int(m): k for k, m in enumerate(np.asarray(target.board.getIds()).ravel())}

    def run(self, frame):
        t = self.target
        if t.type == "charuco":
            corners, ids, _, _ = self.charuco.detectBoard(frame)
            return None if ids is None else (ids.ravel(), corners.reshape(-1, 2))
        if t.is_aruco:
            corners, ids, _ = self.aruco.detectMarkers(frame)
            if ids is None:
                return None
            keep = [k for k, m in enumerate(ids.ravel()) if int(m) in self.index]
            if not keep:
                return None
            feature_ids = np.concatenate([4 * self.index[int(ids.ravel()[k])] + np.arange(4) for k in keep])
            return feature_ids, np.concatenate([corners[k].reshape(4, 2) for k in keep])
        if t.type == "chessboard":
            found, corners = cv2.findChessboardCornersSB(frame, (t.columns - 1, t.rows - 1))
        else:
            flag = cv2.CALIB_CB_SYMMETRIC_GRID if t.type == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
            found, corners = cv2.findCirclesGrid(frame, (t.columns, t.rows), flags=flag)
        return (np.arange(t.feature_count), corners.reshape(-1, 2)) if found else None

    def run_with_pose(self, frame, camera_matrix):
        out = self.run(frame)
        if out is None or len(out[0]) < 6:
            return None
        ids, points = out
        ok, rvec, tvec = cv2.solvePnP(self.target.object_points[ids], points, camera_matrix, DIST)
        return ids, points, make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())


def run_hecal(detector, frame, camera_matrix):
    try:
        detection = detector.detect(frame)
    except TargetNotFoundError:
        return None
    pose = estimate_pose(detection, camera_matrix, DIST)
    return detection.ids, detection.image_points, pose.target2cam


def timed(fn, repeats: int):
    """(result, fastest seconds) of ``repeats`` calls (one when a call takes over 0.1 s)."""
    best, result = np.inf, None
    for k in range(repeats):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
        if k == 0 and best > 0.1:
            break
    return result, best


def evaluate(target, ids, points, estimate, target2cam, camera_matrix):
    """(feature errors px, rotation rad, translation m, numbering) at the grid numbering that fits
    best; numbering is "" (as printed), "turned" or "mirror" (rotation, translation None)."""
    truth = project_points(target.object_points, target2cam, camera_matrix, DIST)
    best = None
    for k, (order, target2turned) in enumerate(grid_turns(target)):
        # Under this numbering, detected id i is the feature the truth numbers order[i].
        errors = np.linalg.norm(points - truth[order[ids]], axis=1)
        if best is None or np.median(errors) < np.median(best[0]):
            best = (errors, target2turned, "" if k == 0 else "mirror" if target2turned is None else "turned")
    errors, target2turned, numbering = best
    if target2turned is None:
        return errors, None, None, numbering
    rotation, translation = transform_distance(estimate, target2cam @ target2turned)
    return errors, rotation, translation, numbering


def part1(frames: int, repeats: int, targets) -> None:
    print("Part 1: hecal (detect + estimate_pose) against plain OpenCV (+ solvePnP), same frames\n")
    header = (f"{'target':<19} {'size':>9} {'method':<13} {'found':>6} {'feat':>6} {'ms':>7} {'x':>5} "
              f"{'px med':>7} {'px p95':>7} {'mrad med':>8} {'mrad max':>8} {'mm med':>7} {'mm max':>7} {'turned':>6} "
              f"{'mirror':>6}")
    print(header)
    print("-" * len(header))
    for name, target in TARGETS.items():
        if name not in targets:
            continue
        for size, camera_matrix in CAMERAS.items():
            views = centred_views(target, frames, rng=11)
            images = [render_view(target, v, camera_matrix, DIST, size) for v in views]
            detector = TargetDetector(target)
            methods = {"hecal": lambda f, d=detector, k=camera_matrix: run_hecal(d, f, k),
                       "plain": lambda f, p=Plain(target), k=camera_matrix: p.run_with_pose(f, k)}
            if name in FAST_TARGETS:
                methods["hecal fast"] = lambda f, d=TargetDetector(target, corners="fast"), k=camera_matrix: \
                    run_hecal(d, f, k)
            if target.is_aruco and target.type != "charuco":
                methods["plain+subpix"] = lambda f, p=Plain(target, subpix=True), k=camera_matrix: p.run_with_pose(f, k)
            stats = {m: {"t": [], "err": [], "rot": [], "trans": [], "found": 0, "feat": 0, "turned": 0, "mirror": 0}
                     for m in methods}
            for target2cam, image in zip(views, images):
                for method, fn in methods.items():
                    out, seconds = timed(lambda fn=fn, image=image: fn(image), repeats)
                    s = stats[method]
                    s["t"].append(seconds)
                    if out is None:
                        continue
                    ids, points, estimate = out
                    s["found"] += 1
                    s["feat"] += len(ids)
                    errors, rotation, translation, numbering = evaluate(target, ids, points, estimate, target2cam,
                                                                        camera_matrix)
                    s["err"].append(errors)
                    if numbering:
                        s[numbering] += 1
                    if rotation is not None:
                        s["rot"].append(rotation * 1e3)
                        s["trans"].append(translation * 1e3)
            plain_ms = np.median(stats["plain"]["t"]) * 1e3
            for method, s in stats.items():
                ms = np.median(s["t"]) * 1e3
                err = np.concatenate(s["err"]) if s["err"] else np.full(1, np.nan)
                rot, trans = (np.array(s[k]) if s[k] else np.full(1, np.nan) for k in ("rot", "trans"))
                ratio = "" if method.startswith("plain") else f"{plain_ms / ms:.2f}"
                print(f"{name:<19} {size[0]:>4}x{size[1]:<4} {method:<13} {s['found']:>3}/{frames:<2} {s['feat']:>6} "
                      f"{ms:>7.2f} {ratio:>5} {np.median(err):>7.3f} {np.percentile(err, 95):>7.3f} "
                      f"{np.median(rot):>8.3f} {rot.max():>8.3f} {np.median(trans):>7.3f} {trans.max():>7.3f} "
                      f"{s['turned']:>6} {s['mirror']:>6}")
        print()
    print("x: plain ms / this row's ms (above 1: faster than plain OpenCV). turned / mirror: frames numbered from "
          "another corner than the printed one / mirrored (see the module docstring).\n")


def part2(n_views: int) -> None:
    target, size = TARGETS["charuco"], (1280, 800)
    camera_matrix = CAMERAS[size]
    detector = TargetDetector(target)
    views = centred_views(target, n_views, rng=2024, distance_m=(0.3, 0.6))
    rotations, translations, all_rot, all_trans = [], [], [], []
    reasons, not_found = Counter(), 0
    for target2cam in views:
        try:
            detection = detector.detect(render_view(target, target2cam, camera_matrix, DIST, size))
        except TargetNotFoundError:
            not_found += 1
            continue
        pose = estimate_pose(detection, camera_matrix, DIST)
        error_rot = rotvec_from_matrix(target2cam[:3, :3].T @ pose.target2cam[:3, :3])
        rotation, translation = np.linalg.norm(error_rot), np.linalg.norm(pose.target2cam[:3, 3] - target2cam[:3, 3])
        all_rot.append(rotation)
        all_trans.append(translation)
        reason = check_quality(pose)
        if reason is None:
            rotations.append(rotation)
            translations.append(translation)
        else:
            reasons[reason.split(" (")[0].split(":")[0]] += 1

    def rms(values):
        return float(np.sqrt(np.mean(np.square(values)))) if values else float("nan")

    print(f"Part 2: hecal's ChArUco pose over {n_views} random views at 1280x800 "
          f"({target.describe()}, 0.3-0.6 m, tilt <= 35 deg, any roll)\n")
    print(f"  accepted by check_quality: {len(rotations)}   rejected: {sum(reasons.values())}   "
          f"not detected: {not_found}")
    print(f"  accepted: RMS rotation {rms(rotations) * 1e3:.3f} mrad, RMS translation {rms(translations) * 1e3:.3f} mm "
          f"(max {max(rotations, default=np.nan) * 1e3:.3f} mrad, {max(translations, default=np.nan) * 1e3:.3f} mm)")
    print(f"  all detected: RMS rotation {rms(all_rot) * 1e3:.3f} mrad, RMS translation {rms(all_trans) * 1e3:.3f} mm")
    for reason, count in reasons.most_common():
        print(f"  rejected {count}: {reason}")
    print()


def part3(frames: int, repeats: int) -> None:
    target, size = TARGETS["charuco"], (1920, 1080)
    camera_matrix = CAMERAS[size]
    detector = TargetDetector(target)
    images = [render_view(target, v, camera_matrix, DIST, size) for v in centred_views(target, frames, rng=11)]
    stages = {name: [] for name in ("downscale (copy for the search)", "marker search (copy)",
                                    "cornerSubPix + bookkeeping (diff)", "detectBoard (interpolate + refine)",
                                    "estimate_pose (IPPE + 2 LM)", "detect + estimate_pose")}
    names = list(stages)
    full_searches = 0
    for image in images:
        (small, scale), t_copy = timed(lambda image=image: detector._search_copy(image), repeats)
        _, t_search = timed(lambda small=small: detector._search(small, detector._aruco_small), repeats)
        quick = detector._aruco_small[0].detectMarkers(small)[1]
        full_searches += quick is None or not detector._board_ids.issubset(quick.ravel().tolist())
        (marker_corners, marker_ids), t_markers = timed(lambda image=image: detector._markers(image), repeats)
        _, t_board = timed(lambda image=image: detector._charuco.detectBoard(image, markerCorners=marker_corners,
                                                                             markerIds=marker_ids), repeats)
        detection = detector.detect(image)
        _, t_pose = timed(lambda d=detection: estimate_pose(d, camera_matrix, DIST), repeats)
        _, t_all = timed(lambda image=image: estimate_pose(detector.detect(image), camera_matrix, DIST), repeats)
        for name, t in zip(names, (t_copy, t_search, max(t_markers - t_copy - t_search, 0.0), t_board, t_pose, t_all)):
            stages[name].append(t)
    print(f"Part 3: where hecal's ChArUco time goes at 1920x1080 (median ms over {frames} frames; "
          f"the three-window search ran on {full_searches} of them)\n")
    for stage, values in stages.items():
        print(f"  {stage:<36} {np.median(values) * 1e3:7.2f}")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--accuracy-views", type=int, default=200)
    parser.add_argument("--parts", default="123", help="which parts to run, e.g. 13")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's)")
    parser.add_argument("--targets", default=",".join(TARGETS), help="part 1's target types, comma-separated")
    args = parser.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads\n")
    if "1" in args.parts:
        part1(args.frames, args.repeats, args.targets.split(","))
    if "2" in args.parts:
        part2(args.accuracy_views)
    if "3" in args.parts:
        part3(args.frames, args.repeats)


if __name__ == "__main__":
    main()
