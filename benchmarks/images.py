"""``hecal solve --images`` against the plain OpenCV pipeline, on the same rendered frames, in one run.

The frames: ``--frames`` (30) random eye-in-hand views at 1928 x 1208 (fx = fy = 1400 px, k1 = -0.1,
k2 = 0.03) of a 28 x 17-corner chessboard of 20 mm squares, 0.85-1.05 m away, tilted up to 30 deg,
rendered exactly (``render_view``: supersample 2, 0.7 px blur, 2 grey levels of noise), with robot
noise 0.5 mrad / 0.2 mm. The renderer's ``project_points`` is the corners' truth.

Part 1, time and memory. The plain pipeline is ``cv2.imread`` + ``findChessboardCorners`` +
``cornerSubPix`` (11 x 11) + ``solvePnP`` per frame, then ``calibrateHandEye`` (TSAI). hecal is
``solve_images`` (the function behind the command): fast corners, the thread pool, the ml solve and
the pixel refinement; also with ``corners="accurate"`` and without the refinement. In-process times
are the fastest of ``--repeats`` runs, hecal and plain interleaved; "x" is hecal / plain. Then
each runs once as its own process (``hecal solve --images`` and the plain pipeline as a script):
wall time, imports included, and peak resident memory.

Part 2, corner error against the truth (px, median, 95th percentile, max) of the three detectors.

Part 3, the pixel refinement alone on the frames' detections: at most 100 features per frame
(hecal's default) against all 476, time and the answer's distance to the truth.

Part 4, the held-out error: leave-one-out, each frame's reprojection RMS (px, all its features)
predicted from its robot pose by the calibration of the other frames refined on their pixels, on
the rendered frames and on the repository's real ChArUco images (tests/data/rosi-charuco-eye-to-hand),
for bounded and all features per frame, and for fast and accurate corners.

Run: ``python benchmarks/images.py [--frames 30] [--repeats 3] [--parts 1234]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _data import ROSI, ROSI_TARGET, rosi_robot_poses  # noqa: E402  (the repository's tests/_data.py)

from hecal.calibration.pipeline import calibrate
from hecal.calibration.pixels import refine_result_on_pixels
from hecal.calibration.posefiles import load_robot_poses, write_robot_poses
from hecal.calibration.solvers.reprojection import predicted_target2cam
from hecal.calibration.verify import reprojection_px
from hecal.fakes.render import project_points, render_view
from hecal.fakes.synthetic import random_views, stations_from_views
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert, make_transform, transform_distance
from hecal.jobs.images import measure_frames, solve_images
from hecal.vision.detect import TargetDetector
from hecal.vision.intrinsics import CameraIntrinsics, load_intrinsics, save_intrinsics
from hecal.vision.targets import TargetSpec

SIZE = (1928, 1208)
K = np.array([[1400.0, 0, 963.5], [0, 1400.0, 603.5], [0, 0, 1]])
DIST = np.array([-0.1, 0.03, 0.0, 0.0, 0.0])
BOARD = TargetSpec(type="chessboard", columns=29, rows=18, square_size_m=0.02, margin_m=0.02)
ROSI_BOARD = TargetSpec(**ROSI_TARGET)
CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)

PLAIN_SCRIPT = '''
import sys, cv2, numpy as np, yaml
folder, rows = sys.argv[1], [line.split(",") for line in open(sys.argv[1] + "/robot.csv").read().split()[1:]]
camera = yaml.safe_load(open(sys.argv[1] + "/plain.yaml"))
k, d, size, obj = (np.array(camera[n], float) for n in ("k", "d", "size", "object_points"))
rg, tg, rc, tc = [], [], [], []
for row in rows:
    grey = cv2.imread(folder + "/" + row[0], cv2.IMREAD_GRAYSCALE)
    found, corners = cv2.findChessboardCorners(grey, tuple(int(v) for v in size))
    if not found:
        continue
    cv2.cornerSubPix(grey, corners, (11, 11), (-1, -1), (3, 30, 0.01))
    ok, rvec, tvec = cv2.solvePnP(obj, corners, k, d)
    rg.append(cv2.Rodrigues(np.array(row[4:7], float))[0]); tg.append(np.array(row[1:4], float))
    rc.append(cv2.Rodrigues(rvec)[0]); tc.append(tvec)
print(cv2.calibrateHandEye(rg, tg, rc, tc, method=cv2.CALIB_HAND_EYE_TSAI)[1].ravel())
'''


def render_session(folder: Path, n: int):
    """The frames, robot poses, target and intrinsics in ``folder``; the true stations."""
    centre = make_transform(np.eye(3), -BOARD.object_points.mean(axis=0))
    views = random_views(n, rng=5, max_tilt_rad=np.radians(30), distance_m=(0.85, 1.05))
    sim = stations_from_views(np.stack([invert(centre) @ v for v in views]), noise=NoiseModel(5e-4, 2e-4, 0, 0),
                              rng=1)
    names = [f"{i:02d}.png" for i in range(n)]
    for name, target2cam in zip(names, sim.target2cam_true):
        frame = render_view(BOARD, target2cam, K, DIST, SIZE, blur_sigma_px=0.7, noise_sigma=2.0, rng=int(name[:2]))
        cv2.imwrite(str(folder / name), frame)
    write_robot_poses(folder / "robot.csv", sim.gripper2base, names)
    BOARD.save(folder / "target.yaml")
    save_intrinsics(folder / "intrinsics.yaml", CameraIntrinsics(K, DIST, SIZE))
    plain = {"k": K.tolist(), "d": DIST.tolist(), "size": [BOARD.columns - 1, BOARD.rows - 1],
             "object_points": BOARD.object_points.tolist()}
    (folder / "plain.yaml").write_text(yaml.safe_dump(plain))
    return sim, names


def plain_corners(grey):
    found, corners = cv2.findChessboardCorners(grey, (BOARD.columns - 1, BOARD.rows - 1))
    if not found:
        return None
    cv2.cornerSubPix(grey, corners, (11, 11), (-1, -1), CRITERIA)
    return corners.reshape(-1, 2)


def plain_pipeline(folder: Path, names, gripper2base):
    """The plain OpenCV pipeline in this process: ``cam2gripper``."""
    rg, tg, rc, tc = [], [], [], []
    for name, g in zip(names, gripper2base):
        grey = cv2.imread(str(folder / name), cv2.IMREAD_GRAYSCALE)
        corners = plain_corners(grey)
        if corners is None:
            continue
        ok, rvec, tvec = cv2.solvePnP(BOARD.object_points, corners, K, DIST)
        rg.append(g[:3, :3])
        tg.append(g[:3, 3])
        rc.append(cv2.Rodrigues(rvec)[0])
        tc.append(tvec)
    rotation, translation = cv2.calibrateHandEye(rg, tg, rc, tc, method=cv2.CALIB_HAND_EYE_TSAI)
    return make_transform(rotation, translation.ravel())


def fastest(fn, repeats: int):
    best, out = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return out, best


def own_process(args) -> tuple[float, float]:
    """(wall s, peak resident MB) of a command run as its own process.

    The peak is GNU time's ``%M``: a child forked from this process would count this process's
    pages (the rendered frames) in its own peak, one forked from ``time`` does not.
    """
    start = time.perf_counter()
    done = subprocess.run(["/usr/bin/time", "-f", "%M", *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{args[:3]} failed: {done.stderr[-500:]}")
    return wall, int(done.stderr.split()[-1]) / 1024.0


def part1(folder, sim, names, repeats):
    print(f"Part 1: {len(names)} frames of {SIZE[0]}x{SIZE[1]}, a {BOARD.columns - 1}x{BOARD.rows - 1}-corner "
          "chessboard: time, and the answer's error against the truth\n")
    robot = load_robot_poses(folder / "robot.csv")
    camera = CameraIntrinsics(K, DIST, SIZE)
    runs = {
        "plain OpenCV": lambda: plain_pipeline(folder, names, robot.gripper2base),
        "hecal (fast corners)": lambda: solve_images(folder, robot, BOARD, camera).result.transform,
        "hecal, no pixel refinement": lambda: solve_images(folder, robot, BOARD, camera, refine=False).result.transform,
        "hecal (accurate corners)": lambda: solve_images(folder, robot, BOARD, camera,
                                                         corners="accurate").result.transform,
    }
    times = {}
    for name, fn in runs.items():
        x, seconds = fastest(fn, 1 if "accurate" in name else repeats)
        times[name] = seconds
        rotation, translation = transform_distance(x, sim.truth)
        ratio = "" if name == "plain OpenCV" else f"{seconds / times['plain OpenCV']:.2f}"
        print(f"  {name:<28} {seconds:7.2f} s  x {ratio:>5}   "
              f"error {rotation * 1e3:.3f} mrad, {translation * 1e3:.3f} mm")
    print("\n  as their own processes (imports included):")
    hecal = own_process([sys.executable, "-m", "hecal", "solve", "--images", str(folder), "--poses",
                         str(folder / "robot.csv"), "--target", str(folder / "target.yaml"), "--intrinsics",
                         str(folder / "intrinsics.yaml")])
    plain_file = folder / "plain.py"
    plain_file.write_text(PLAIN_SCRIPT)
    plain = own_process([sys.executable, str(plain_file), str(folder)])
    for name, (wall, peak) in (("plain OpenCV script", plain), ("hecal solve --images", hecal)):
        print(f"  {name:<28} {wall:7.2f} s  peak {peak:6.0f} MB")
    importing = own_process([sys.executable, "-c", "import hecal.cli"])
    print(f"  import hecal.cli alone       {importing[0]:7.2f} s  peak {importing[1]:6.0f} MB")
    print(f"  ratio hecal / plain: {hecal[0] / plain[0]:.2f} (time), {hecal[1] / plain[1]:.2f} (memory)\n")


def part2(folder, sim, names):
    detectors = {"plain OpenCV": plain_corners}
    for mode in ("fast", "accurate"):
        detector = TargetDetector(BOARD, corners=mode)
        detectors[f"hecal {mode}"] = lambda grey, d=detector: d.detect(grey).image_points
    errors = {name: [] for name in detectors}
    for name, target2cam in zip(names, sim.target2cam_true):
        grey = cv2.imread(str(folder / name), cv2.IMREAD_GRAYSCALE)
        truth = project_points(BOARD.object_points, target2cam, K, DIST)
        for method, detect in detectors.items():
            points = detect(grey)
            # the 28 x 17 board looks the same turned 180 deg: score the numbering that fits
            errors[method].append(min((np.linalg.norm(points - truth, axis=1),
                                       np.linalg.norm(points[::-1] - truth, axis=1)), key=np.median))
    print("Part 2: corner error against the renderer's truth (px)\n")
    for method, values in errors.items():
        e = np.concatenate(values)
        print(f"  {method:<16} median {np.median(e):.4f}  p95 {np.percentile(e, 95):.4f}  max {e.max():.4f}")
    print()


def part3(folder, sim, names):
    robot = load_robot_poses(folder / "robot.csv")
    camera = CameraIntrinsics(K, DIST, SIZE)
    frames, _ = measure_frames(folder, names, BOARD, camera, corners="fast")
    c = np.stack([f.pose.target2cam for f in frames])
    start = calibrate(robot.gripper2base, c, reject_outliers=False)
    print(f"Part 3: the pixel refinement alone, {len(names)} frames x {len(frames[0].detection)} corners\n")
    for cap in (100, 10_000):
        (result, _), seconds = fastest(lambda cap=cap: refine_result_on_pixels(
            start, robot.gripper2base, [f.detection for f in frames], camera, c, max_features=cap), 2)
        rotation, translation = transform_distance(result.transform, sim.truth)
        label = "at most 100 per frame" if cap == 100 else "all features"
        print(f"  {label:<22} {seconds:6.2f} s   error {rotation * 1e3:.3f} mrad, {translation * 1e3:.3f} mm")
    print()


def leave_one_out_px(gripper2base, frames, camera, setup, cap) -> float:
    """RMS over the frames of the held-out reprojection RMS (px) of each, as the module docstring says."""
    c = np.stack([f.pose.target2cam for f in frames])
    detections = [f.detection for f in frames]
    errors = []
    for i in range(len(frames)):
        train = [j for j in range(len(frames)) if j != i]
        start = calibrate(gripper2base[train], c[train], setup=setup, reject_outliers=False)
        result, _ = refine_result_on_pixels(start, gripper2base[train], [detections[j] for j in train], camera,
                                            c[train], max_features=cap)
        predicted = predicted_target2cam(gripper2base[[i]], result.transform, result.fixed, setup)
        errors.append(reprojection_px(predicted, [detections[i]], camera)[0])
    return float(np.sqrt(np.mean(np.square(errors))))


def rosi_session():
    names, poses = rosi_robot_poses()
    return names, np.stack(poses)


def part4(folder, names):
    print("Part 4: held-out error, leave-one-out reprojection RMS (px) with the pixel refinement\n")
    robot = load_robot_poses(folder / "robot.csv")
    rosi_names, rosi_poses = rosi_session()
    rosi_camera = load_intrinsics(ROSI / "cal_data.yaml")
    for corners in ("fast", "accurate"):
        rendered, _ = measure_frames(folder, names, BOARD, CameraIntrinsics(K, DIST, SIZE), corners=corners)
        real, _ = measure_frames(ROSI / "images", rosi_names, ROSI_BOARD, rosi_camera, corners=corners)
        for cap in (100, 10_000):
            label = "<= 100 features" if cap == 100 else "all features"
            a = leave_one_out_px(robot.gripper2base, rendered, CameraIntrinsics(K, DIST, SIZE), "eye-in-hand", cap)
            b = leave_one_out_px(rosi_poses, real, rosi_camera, "eye-to-hand", cap)
            print(f"  {corners:<8} corners, {label:<16} rendered {a:.4f}   real ChArUco {b:.4f}")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--parts", default="1234")
    args = parser.parse_args()
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads\n")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sim, names = render_session(folder, args.frames)
        if "1" in args.parts:
            part1(folder, sim, names, args.repeats)
        if "2" in args.parts:
            part2(folder, sim, names)
        if "3" in args.parts:
            part3(folder, sim, names)
        if "4" in args.parts:
            part4(folder, names)


if __name__ == "__main__":
    main()
