"""Calibration from recorded images: the ROS-Industrial ChArUco set, rendered sessions, bad input."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml
from _data import DATA
from typer.testing import CliRunner

from hecal.calibration.posefiles import write_robot_poses
from hecal.cli import app
from hecal.errors import BadInputError, BadInputFileError, InconsistentPosesError
from hecal.fakes.render import render_view
from hecal.fakes.synthetic import random_stations
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import make_transform, matrix_from_quaternion, transform_distance
from hecal.jobs.images import solve_images
from hecal.vision.intrinsics import CameraIntrinsics, save_intrinsics
from hecal.vision.targets import TargetSpec

ROSI = DATA / "rosi-charuco-eye-to-hand"
ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}
#: SOURCE.md's own check (OpenCV PARK on the 13 PnP poses): cam2base. Not ground truth.
ROSI_PARK = np.array([
    [-0.99460, 0.09448, -0.04292, -0.02906],
    [0.00353, -0.38255, -0.92393, 1.27093],
    [-0.10372, -0.91909, 0.38015, 0.27988],
    [0.0, 0.0, 0.0, 1.0],
])
ROSI_SPEC = (
    "type: charuco\ncolumns: 5\nrows: 7\nsquare_size_m: 0.036195\nmarker_size_m: 0.018256\ndictionary: DICT_6X6_250\n"
)


@pytest.fixture(scope="module")
def rosi(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rosi")
    names, poses = [], []
    for entry in yaml.safe_load((ROSI / "cal_data_subset.yaml").read_text())["data"]:
        p = yaml.safe_load((ROSI / entry["pose"]).read_text())
        rotation = matrix_from_quaternion([p["qx"], p["qy"], p["qz"], p["qw"]], "xyzw")
        poses.append(make_transform(rotation, [p["x"], p["y"], p["z"]]))
        names.append(entry["image"].split("/")[-1])
    robot = write_robot_poses(tmp / "robot.csv", np.stack(poses), names)
    target = tmp / "target.yaml"
    target.write_text(ROSI_SPEC)
    return {"robot": robot, "target": target, "intrinsics": ROSI / "cal_data.yaml", "tmp": tmp}


@pytest.fixture(scope="module")
def rosi_solved(rosi):
    return solve_images(ROSI / "images", rosi["robot"], rosi["target"], rosi["intrinsics"], setup="eye-to-hand")


def test_rosi_images_solve_close_to_source_md_and_pixels_fit(rosi_solved):
    r = rosi_solved
    assert all(f.usable for f in r.frames) and len(r.frames) == 13
    rot, trans = transform_distance(r.result.transform, ROSI_PARK)
    # SOURCE.md: PARK is 12.7 mm / 0.74 deg from upstream's own guess and the methods spread by
    # up to 7 mm / 1.3 deg, so agreement within 15 mm and 1 deg is what these data support.
    assert trans < 0.015 and rot < np.radians(1.0)
    assert r.result.method == "ml+pixels"
    # kept because it predicts held-out frames better (4-fold reprojection), as on this set it does
    choice = r.result.pixel_choice
    assert choice.used and choice.held_out_px_with < 0.95 * choice.held_out_px_without
    # upstream's test accepts a residual below 1.5 px; the pixel refinement gets every frame near
    # the detection noise, far below the PnP-pose solve's predictions
    assert np.all(r.refinement.rms_px_after < 1.7)
    assert np.sqrt(np.mean(r.refinement.rms_px_after**2)) < 0.5 * np.sqrt(np.mean(r.refinement.rms_px_before**2))
    # the frames' pose covariances enter the noise choice, ranked by held-out reprojection error
    noise = r.to_dict()
    assert noise["noise_choice"]["camera_noise_measured"] is True
    assert noise["noise_choice"]["by"] == "leave-one-out prediction, reprojection px"


def test_rosi_json_output_has_per_image_quality(rosi, tmp_path):
    out = CliRunner().invoke(app, [
        "solve", "--images", str(ROSI / "images"), "--poses", str(rosi["robot"]), "--target", str(rosi["target"]),
        "--intrinsics", str(rosi["intrinsics"]), "--setup", "eye-to-hand", "--json", "-o", str(tmp_path / "r.yaml"),
    ], env=ENV)
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data["frames"][0]["image"] == "0.png"
    assert len(data["frames"]) == 13 and all(f["used"] for f in data["frames"])
    assert all(0.3 < f["rms_px"] < 1.1 for f in data["frames"])
    assert data["reprojection"]["rms_px_after"] < data["reprojection"]["rms_px_before"]
    assert data["frames"] and data["frames"][0]["features"] == 24
    assert yaml.safe_load((tmp_path / "r.yaml").read_text())["frames"][5]["image"] == "6.png"


def _rendered_session(tmp, n=10, noise=NoiseModel(3e-4, 1e-4, 1e-9, 1e-9), seed=4):
    """An eye-in-hand image session rendered from a known truth: images + robot CSV + specs."""
    spec = TargetSpec(type="charuco", columns=8, rows=6, square_size_m=0.03, marker_size_m=0.022, origin="center")
    k = np.array([[900.0, 0, 640], [0, 900.0, 400], [0, 0, 1]])
    dist = np.array([-0.12, 0.05, 0.0, 0.0, 0.0])
    sim = random_stations(n, noise=noise, rng=seed)
    names = []
    for i, target2cam in enumerate(sim.target2cam_true):
        name = f"{i:02d}.png"
        cv2.imwrite(str(tmp / name), render_view(spec, target2cam, k, dist, (1280, 800), noise_sigma=2.0, rng=i))
        names.append(name)
    robot = write_robot_poses(tmp / "robot.csv", sim.gripper2base, names)
    camera = CameraIntrinsics(k, dist, (1280, 800))
    return sim, spec, robot, camera


def test_rendered_session_recovers_the_truth(tmp_path):
    sim, spec, robot, camera = _rendered_session(tmp_path)
    r = solve_images(tmp_path, robot, spec, camera)
    rot, trans = transform_distance(r.result.transform, sim.truth)
    # robot noise 0.3 mrad / 0.1 mm, 10 stations, clean pixels: well under 1 mrad and 1 mm
    assert rot < 1e-3 and trans < 1e-3
    assert np.all(r.refinement.rms_px_after < 0.5)  # 2 grey levels of noise: sub-pixel everywhere


def test_without_intrinsics_the_camera_is_calibrated_from_the_images(tmp_path):
    sim, spec, robot, camera = _rendered_session(tmp_path, n=12)
    r = solve_images(tmp_path, robot, spec, None)
    assert any("no intrinsics given" in w for w in r.warnings)
    assert r.intrinsics.fx == pytest.approx(900.0, rel=0.02)
    rot, trans = transform_distance(r.result.transform, sim.truth)
    assert rot < 5e-3 and trans < 5e-3


def test_missing_and_unreadable_images_are_rejected_with_reasons(tmp_path):
    sim, spec, robot, camera = _rendered_session(tmp_path, n=8)
    (tmp_path / "03.png").unlink()
    (tmp_path / "05.png").write_bytes(b"garbage")
    blank = np.full((800, 1280), 180, np.uint8)
    cv2.imwrite(str(tmp_path / "06.png"), blank)
    r = solve_images(tmp_path, robot, spec, camera)
    reasons = {f.name: f.rejected for f in r.frames}
    assert "not found" in reasons["03.png"]
    assert "not a readable image" in reasons["05.png"]
    assert "target not found" in reasons["06.png"]
    assert sum(f.usable for f in r.frames) == 5
    assert r.result.stations_used == list(range(5))


def test_too_few_usable_images_is_one_clear_error(tmp_path):
    sim, spec, robot, camera = _rendered_session(tmp_path, n=4)
    for name in ("00.png", "01.png"):
        (tmp_path / name).unlink()
    with pytest.raises(BadInputError, match="only 2 of 4 images are usable"):
        solve_images(tmp_path, robot, spec, camera)


def test_cli_image_errors_are_one_line(rosi, tmp_path):
    def run(*args):
        out = CliRunner().invoke(app, ["solve", *map(str, args)], env=ENV)
        lines = [line for line in out.output.splitlines() if line.strip()]
        assert out.exit_code == 2, out.output
        assert len(lines) == 1 and lines[0].startswith("error: "), out.output
        return lines[0]

    assert "--target" in run("--images", ROSI / "images", "--poses", rosi["robot"])
    assert "image directory not found" in run("--images", tmp_path / "nope", "--poses", rosi["robot"],
                                              "--target", rosi["target"], "--intrinsics", rosi["intrinsics"])
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("image,x,y\n0.png,1,2\n")
    assert "header" in run("--images", ROSI / "images", "--poses", bad_csv, "--target", rosi["target"])
    assert "target spec not found" in run("--images", ROSI / "images", "--poses", rosi["robot"],
                                          "--target", tmp_path / "none.yaml")


def test_cli_images_millimetres_under_metre_headers_suggest_a_fix_that_works(rosi, tmp_path):
    lines = rosi["robot"].read_text().splitlines()
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
    mm_rows = [[r[0], *(f"{float(v) * 1000:.9f}" for v in r[1:4]), *r[4:]] for r in rows]
    mm_under_m = tmp_path / "mm_under_m.csv"
    mm_under_m.write_text("\n".join(",".join(r) for r in [header, *mm_rows]) + "\n")
    common = ["--images", ROSI / "images", "--target", rosi["target"], "--intrinsics", rosi["intrinsics"],
              "--setup", "eye-to-hand", "--no-pixel-refinement"]

    def run(poses, *extra):
        return CliRunner().invoke(app, ["solve", *map(str, [*common, "--poses", poses, *extra])], env=ENV)

    line = run(mm_under_m).output.strip()
    assert line.startswith("error: ") and "gripper2base_x_mm, gripper2base_y_mm, gripper2base_z_mm" in line
    assert "--units mm" not in line  # the header names the unit: the flag cannot fix it
    # --units reaches the robot-pose CSV: against _m headers it says so instead of being ignored.
    assert "drop --units mm, or rename the columns to _mm" in run(mm_under_m, "--units", "mm").output
    renamed = tmp_path / "renamed.csv"
    fixed_header = [h.replace("_x_m", "_x_mm").replace("_y_m", "_y_mm").replace("_z_m", "_z_mm") for h in header]
    renamed.write_text("\n".join(",".join(r) for r in [fixed_header, *mm_rows]) + "\n")
    for extra in ((), ("--units", "mm")):
        done = run(renamed, "--json", *extra)
        assert done.exit_code == 0, done.output
        translation = np.array(json.loads(done.stdout)["translation_m"])
        np.testing.assert_allclose(translation, ROSI_PARK[:3, 3], atol=0.02)


def test_rosi_real_images_fit_and_the_wrong_setup_is_refused_unless_forced(rosi, rosi_solved):
    assert not any("do not fit together" in w for w in rosi_solved.to_dict()["warnings"])
    args = (ROSI / "images", rosi["robot"], rosi["target"], rosi["intrinsics"])
    with pytest.raises(InconsistentPosesError, match="did you mean --setup eye-to-hand"):
        solve_images(*args, setup="eye-in-hand", refine=False)
    forced = solve_images(*args, setup="eye-in-hand", refine=False, force=True)
    assert any("did you mean --setup eye-to-hand" in w for w in forced.to_dict()["warnings"])


def test_bad_robot_pose_file_names_the_line(tmp_path):
    from hecal.calibration.posefiles import ROBOT_CSV_HEADER, load_robot_poses

    path = tmp_path / "robot.csv"
    path.write_text(",".join(ROBOT_CSV_HEADER) + "\n0.png,0.1,0.2,0.3,0,0,nan\n")
    with pytest.raises(BadInputFileError, match="line 2"):
        load_robot_poses(path)
    path.write_text(",".join(ROBOT_CSV_HEADER) + "\n0.png,0.1,0.2,0.3,0,0,0\n0.png,0.1,0.2,0.3,0,0,0\n")
    with pytest.raises(BadInputFileError, match="listed twice"):
        load_robot_poses(path)


def test_a_frame_of_another_size_than_the_intrinsics_is_rejected_with_its_reason(tmp_path):
    """Issue 13, row 5: one image at half size (the same aspect ratio, so the intrinsics could be
    rescaled to it) among good ones is not used; the others give the answer."""
    sim, spec, robot, camera = _rendered_session(tmp_path, n=8)
    full = cv2.imread(str(tmp_path / "04.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / "04.png"), cv2.resize(full, (640, 400), interpolation=cv2.INTER_AREA))
    r = solve_images(tmp_path, robot, spec, camera)
    reasons = {f.name: f.rejected for f in r.frames}
    assert reasons["04.png"] == ("image is 640x400 px but the intrinsics are for 1280x800: record every image at "
                                 "1280x800, or give intrinsics calibrated at 640x400")
    assert r.frames[4].detection is None and sum(f.usable for f in r.frames) == 7
    assert "04.png" not in r.station_names
    rot, trans = transform_distance(r.result.transform, sim.truth)
    assert rot < 1e-3 and trans < 1e-3
    # the command prints it on the image's own progress line, and uses the other 7
    spec.save(tmp_path / "spec.yaml")
    save_intrinsics(tmp_path / "camera.yaml", camera)
    out = CliRunner().invoke(app, ["solve", "--images", str(tmp_path), "--poses", str(robot), "--target",
                                   str(tmp_path / "spec.yaml"), "--intrinsics", str(tmp_path / "camera.yaml")],
                             env=ENV)
    assert out.exit_code == 0, out.output
    lines = out.stdout.splitlines()
    assert f"  04.png (5/8) rejected: {reasons['04.png']}" in lines
    assert sum(line.startswith("  0") and "features, PnP RMS" in line for line in lines) == 7
    assert "frames (7 of 8 used)" in out.stdout


def test_frames_are_measured_in_a_pool_with_one_progress_call_each_in_order(tmp_path):
    from hecal.jobs.images import measure_frames

    sim, spec, robot, camera = _rendered_session(tmp_path, n=8)
    (tmp_path / "02.png").unlink()
    names = [f"{i:02d}.png" for i in range(8)]
    calls = {1: [], 2: []}
    results = {}
    for workers in calls:
        results[workers], _ = measure_frames(tmp_path, names, spec, camera, corners="fast", workers=workers,
                                             progress=lambda f, k, n, w=workers: calls[w].append((f.name, k, n)))
    assert calls[1] == calls[2] == [(name, k + 1, 8) for k, name in enumerate(names)]
    for serial, pooled in zip(results[1], results[2]):
        assert serial.rejected == pooled.rejected
        if serial.detection is not None:
            np.testing.assert_array_equal(serial.detection.image_points, pooled.detection.image_points)
            np.testing.assert_array_equal(serial.pose.target2cam, pooled.pose.target2cam)
    assert "not found" in results[2][2].rejected and sum(f.usable for f in results[2]) == 7


def test_cli_corners_option_reaches_the_detector(rosi, monkeypatch):
    import hecal.jobs.images as images_module  # hecal solve imports solve_images from it when it runs

    seen = []

    def solve(*args, **kwargs):
        seen.append(kwargs["corners"])
        return solve_images(*args, **kwargs)

    monkeypatch.setattr(images_module, "solve_images", solve)
    base = ["solve", "--images", str(ROSI / "images"), "--poses", str(rosi["robot"]), "--target", str(rosi["target"]),
            "--intrinsics", str(rosi["intrinsics"]), "--setup", "eye-to-hand", "--json"]
    for extra in ([], ["--corners", "accurate"]):
        out = CliRunner().invoke(app, base + extra, env=ENV)
        assert out.exit_code == 0, out.output
        assert len(json.loads(out.stdout)["frames"]) == 13
        # --json: the per-image progress lines go to stderr, so stdout stays one JSON object
        assert out.stderr.count(" features, PnP RMS ") == 13
    assert seen == ["fast", "accurate"]
    out = CliRunner().invoke(app, base + ["--corners", "quick"], env=ENV)
    assert out.exit_code == 2
