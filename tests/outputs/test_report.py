"""Ready-to-paste forms, result.yaml, and the HTML report (parsed, and rendered in headless Chromium)."""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import subprocess
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from hecal.acquisition.session import Session
from hecal.cli import app
from hecal.errors import BadInputError
from hecal.fakes import cell as sim
from hecal.geometry.se3 import make_transform, matrix_from_quaternion, transform_from_pose_vector
from hecal.jobs.handeye import run_handeye
from hecal.outputs.forms import (
    FrameNames,
    easy_handeye_yaml,
    forms,
    forms_from_result,
    matrix_from_urdf_rpy,
    result_yaml,
    transform_from_ur_pose_vector_mm_rad,
    urdf_rpy_from_matrix,
)
from hecal.outputs.report import PLOTS, against_n_table, build_report, station_layout

CHROMIUM = Path("/usr/bin/chromium")
PLAIN_ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None, "COLUMNS": "200"}
#: matplotlib's default blue (C0) and orange (C1), the bar colours of the plots.
BLUE_BGR, ORANGE_BGR = (180, 119, 31), (14, 127, 255)


def _random_transforms(count: int, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    rotations = Rotation.random(count, random_state=seed).as_matrix()
    return [make_transform(r, rng.uniform(-0.3, 0.3, 3)) for r in rotations]


# ------------------------------------------------------------------------------ forms


def _flags(command: str) -> dict:
    tokens = command.split()
    return {tokens[k][2:]: tokens[k + 1] for k in range(len(tokens)) if tokens[k].startswith("--")}


def _from_xyz_q(xyz, q_xyzw) -> np.ndarray:
    return make_transform(matrix_from_quaternion(np.asarray(q_xyzw, dtype=float), "xyzw"), np.asarray(xyz, dtype=float))


@pytest.mark.parametrize("frames,parent", [("cam2gripper", "tool0"), ("cam2base", "base_link")])
def test_ros_static_transform_publisher_forms_give_back_the_transform(frames, parent):
    for x in _random_transforms(5):
        f = forms(x, frames)
        assert (f["parent_frame"], f["child_frame"]) == (parent, "camera_optical_frame")
        ros2 = f["ros2_static_transform_publisher"]
        assert ros2.startswith("ros2 run tf2_ros static_transform_publisher --x ")
        flags = _flags(ros2)
        assert flags["frame-id"] == parent and flags["child-frame-id"] == "camera_optical_frame"
        again = _from_xyz_q([flags[k] for k in "xyz"], [flags[k] for k in ("qx", "qy", "qz", "qw")])
        np.testing.assert_allclose(again, x, atol=2e-6)  # printed to 1 um and 1e-9
        ros1 = f["ros1_static_transform_publisher"].split()
        assert ros1[:3] == ["rosrun", "tf2_ros", "static_transform_publisher"] and len(ros1) == 12
        assert ros1[-2:] == [parent, "camera_optical_frame"]
        np.testing.assert_allclose(_from_xyz_q(ros1[3:6], ros1[6:10]), x, atol=2e-6)


def test_easy_handeye_yaml_loads_with_the_frames_and_the_transform():
    x = _random_transforms(1, seed=5)[0]
    hand = yaml.safe_load(forms(x, "cam2gripper")["easy_handeye_yaml"])
    assert hand["eye_on_hand"] is True
    assert (hand["robot_base_frame"], hand["robot_effector_frame"], hand["tracking_base_frame"]) == (
        "base_link", "tool0", "camera_optical_frame")
    t = hand["transformation"]
    np.testing.assert_allclose(_from_xyz_q([t["x"], t["y"], t["z"]], [t["qx"], t["qy"], t["qz"], t["qw"]]), x,
                               atol=2e-6)
    cell = yaml.safe_load(forms(x, "cam2base", note="made by a test\nsecond line")["easy_handeye_yaml"])
    assert cell["eye_on_hand"] is False and cell["robot_base_frame"] == "base_link"
    assert cell["transformation"] == hand["transformation"]
    # frame names YAML would read as something else stay strings
    odd = yaml.safe_load(easy_handeye_yaml(x, "cam2base", FrameNames(base="true", flange="null", camera="on")))
    assert (odd["robot_base_frame"], odd["robot_effector_frame"], odd["tracking_base_frame"]) == ("true", "null", "on")


def _elementary(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def test_urdf_rpy_is_fixed_axis_roll_pitch_yaw():
    # known angles: each elementary rotation lands on its own angle
    np.testing.assert_allclose(urdf_rpy_from_matrix(_elementary(0, 0.3)), [0.3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(urdf_rpy_from_matrix(_elementary(1, -0.4)), [0, -0.4, 0], atol=1e-12)
    np.testing.assert_allclose(urdf_rpy_from_matrix(_elementary(2, 1.2)), [0, 0, 1.2], atol=1e-12)
    rotations = [x[:3, :3] for x in _random_transforms(50, seed=11)]
    rotations += [_elementary(1, np.pi / 2) @ _elementary(0, 0.7), _elementary(1, -np.pi / 2) @ _elementary(2, 0.2),
                  _elementary(0, np.pi), np.eye(3)]  # gimbal lock (pitch = +-90 deg), half turn, identity
    for r in rotations:
        roll, pitch, yaw = urdf_rpy_from_matrix(r)
        assert -np.pi / 2 - 1e-12 <= pitch <= np.pi / 2 + 1e-12
        # URDF: R = Rz(yaw) Ry(pitch) Rx(roll), checked with scipy's single-axis rotations ...
        composed = (Rotation.from_euler("z", yaw) * Rotation.from_euler("y", pitch) * Rotation.from_euler("x", roll))
        np.testing.assert_allclose(composed.as_matrix(), r, atol=1e-9)
        # ... and with hand-written elementary matrices
        np.testing.assert_allclose(_elementary(2, yaw) @ _elementary(1, pitch) @ _elementary(0, roll), r, atol=1e-9)
        np.testing.assert_allclose(matrix_from_urdf_rpy([roll, pitch, yaw]), r, atol=1e-9)


def test_urdf_joint_snippet_parses_and_places_the_camera():
    x = _random_transforms(1, seed=8)[0]
    joint = ET.fromstring(forms(x, "cam2gripper")["urdf_joint"].split("-->")[-1])
    assert joint.tag == "joint" and joint.get("type") == "fixed"
    assert joint.find("parent").get("link") == "tool0" and joint.find("child").get("link") == "camera_optical_frame"
    origin = joint.find("origin")
    xyz = [float(v) for v in origin.get("xyz").split()]
    rpy = [float(v) for v in origin.get("rpy").split()]
    np.testing.assert_allclose(make_transform(matrix_from_urdf_rpy(rpy), xyz), x, atol=2e-6)
    # the provenance comment is valid XML too
    with_note = forms(x, "cam2gripper", note="a -- note with <b> & dashes")["urdf_joint"]
    assert ET.fromstring(f"<robot>{with_note}</robot>").find("joint").get("name") == "tool0_to_camera_optical_frame"


def test_ur_pendant_vector_is_mm_and_rotation_vector():
    for x in _random_transforms(5, seed=4):
        f = forms(x, "cam2gripper")
        pose = np.asarray(f["ur_pendant_pose_mm_rad"])
        np.testing.assert_allclose(pose[:3], x[:3, 3] * 1e3, atol=1e-3)  # millimetres
        np.testing.assert_allclose(transform_from_ur_pose_vector_mm_rad(pose), x, atol=5e-6)
        assert "TCP" in f["ur_pendant"]
        script = [float(v) for v in f["urscript_pose"].removeprefix("p[").removesuffix("]").split(",")]
        np.testing.assert_allclose(transform_from_pose_vector(script), x, atol=5e-6)  # metres in URScript
    assert "base" in forms(np.eye(4), "cam2base")["ur_pendant"]


def test_frame_names_are_configurable_and_checked():
    names = FrameNames(base="base", flange="flange", camera="oak_rgb_camera_optical_frame")
    x = _random_transforms(1)[0]
    hand = forms(x, "cam2gripper", names)
    assert "--frame-id flange --child-frame-id oak_rgb_camera_optical_frame" in hand["ros2_static_transform_publisher"]
    assert '<parent link="flange"/>' in hand["urdf_joint"]
    cell = forms(x, "cam2base", names)
    assert cell["ros1_static_transform_publisher"].endswith(" base oak_rgb_camera_optical_frame")
    assert yaml.safe_load(cell["easy_handeye_yaml"])["robot_effector_frame"] == "flange"
    for bad in ("camera frame", "", "a'b", '"x"', "0abc"):
        with pytest.raises(BadInputError, match="not a tf frame name"):
            FrameNames(camera=bad)
    with pytest.raises(BadInputError, match="not a hand-eye transform"):
        forms(x, "target2base")


# ------------------------------------------------------------------------------ a session


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory):
    sim.reset_cells()
    directory = tmp_path_factory.mktemp("report") / "session"
    run_handeye(directory, stations=10, dry_run=True, seed=2)
    sim.reset_cells()
    return directory


def _copy_session(session_dir: Path, tmp_path: Path, edit=None) -> Path:
    copy = tmp_path / "session"
    shutil.copytree(session_dir, copy, ignore=shutil.ignore_patterns("report*"))
    if edit is not None:
        result = json.loads((copy / "result.json").read_text())
        edit(result)
        (copy / "result.json").write_text(json.dumps(result))
    return copy


def test_result_json_and_yaml_carry_verification_uncertainty_and_forms(session_dir):
    result = json.loads((session_dir / "result.json").read_text())
    assert (session_dir / "result.yaml").is_file()
    assert yaml.safe_load((session_dir / "result.yaml").read_text()) == result
    assert result["verification"]["rms_rotation_mrad"] > 0 and len(result["std_rotation_rad"]) == 3
    f = result["forms"]
    assert f == forms_from_result({k: v for k, v in result.items() if k != "forms"})
    flags = _flags(f["ros2_static_transform_publisher"])
    again = _from_xyz_q([flags[k] for k in "xyz"], [flags[k] for k in ("qx", "qy", "qz", "qw")])
    np.testing.assert_allclose(again, result["transform"], atol=2e-6)
    assert f["parent_frame"] == "tool0" and yaml.safe_load(f["easy_handeye_yaml"])["eye_on_hand"] is True
    # the YAML writer keeps multi-line forms readable (literal blocks) and loads back any result
    text = result_yaml(result)
    assert "urdf_joint: |" in text and "easy_handeye_yaml: |" in text


class _Page(HTMLParser):
    """The parts of the report page the tests look at."""

    def __init__(self):
        super().__init__()
        self.sections, self.h2, self.images, self.figures, self.absent = [], [], [], [], {}
        self.tags, self.links, self.text = set(), [], []
        self._in, self._absent_id = None, None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.add(tag)
        self.links += [attrs[k] for k in ("src", "href") if k in attrs]
        if tag == "section":
            self.sections.append(attrs.get("id"))
        elif tag == "h2":
            self._in = "h2"
            self.h2.append("")
        elif tag == "img":
            self.images.append(attrs)
        elif tag == "figure":
            self.figures.append(attrs.get("id"))
        elif tag == "p" and "absent" in (attrs.get("class") or ""):
            self._absent_id = attrs.get("id")
            self.absent[self._absent_id] = ""

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in = None
        if tag == "p":
            self._absent_id = None

    def handle_data(self, data):
        self.text.append(data)
        if self._in == "h2":
            self.h2[-1] += data
        if self._absent_id is not None:
            self.absent[self._absent_id] += data


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return page


def _decode_png(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


def test_report_is_one_page_with_sections_embedded_plots_and_png_files(session_dir, tmp_path):
    session = _copy_session(session_dir, tmp_path, lambda r: r["verification"].pop("against_n", None))
    (tmp_path / "out").mkdir()
    report = build_report(session, tmp_path / "out" / "calib.html")
    assert report.html_path == tmp_path / "out" / "calib.html"
    page = _parse(report.html_path)
    assert page.sections == ["verdict", "result", "forms", "plots", "stations", "settings"]
    assert page.h2 == ["Verdict", "Result", "Ready-to-paste forms", "Plots", "Stations", "Settings"]
    # self-contained: no script, no stylesheet link, every image inline
    assert not {"script", "link", "iframe"} & page.tags
    assert page.links and all(link.startswith("data:image/png;base64,") for link in page.links)
    drawn = ["verification", "residuals", "layout", "quality"]
    assert page.figures == [f"plot-{k}" for k in drawn]
    assert sorted(report.png_paths) == sorted(drawn)
    for key, image in zip(drawn, page.images):
        assert image["alt"] == PLOTS[key]
        data = base64.b64decode(image["src"].split(",", 1)[1])
        assert data == report.png_paths[key].read_bytes()  # the PNG next to the page is the embedded one
        assert report.png_paths[key] == tmp_path / "out" / f"calib-{key}.png"
        pixels = _decode_png(data)
        assert pixels.shape[0] > 200 and pixels.shape[1] > 600 and pixels.std() > 10
    # the against-N plot is absent, and one line says so
    assert list(page.absent) == ["absent-verification-vs-n"]
    line = page.absent["absent-verification-vs-n"]
    assert "against N" in line and "absent" in line
    assert report.absent == [" ".join(page.absent["absent-verification-vs-n"].split())]
    text = " ".join(" ".join(page.text).split())
    result = json.loads((session / "result.json").read_text())
    assert result["analysis"]["message"] in text and "unique" in text
    # the top box says the final word the command's last line says, with its figures
    assert result["verdict"]["word"] in text and result["verdict"]["reasons"][0] in text
    assert result["forms"]["ros2_static_transform_publisher"] in text
    assert f"RMS {result['verification']['rms_rotation_mrad']:.3f} mrad" in text
    assert "dry-run error against the simulated truth" in text
    assert "quality threshold max_rms_px" in text and "sim://" in text  # the settings
    assert f"noise model chosen {result['noise_choice']['chosen']}: {result['noise_choice']['reason']}" in text
    t_mm = np.asarray(result["translation_m"]) * 1e3
    assert ", ".join(f"{v:.3f}" for v in t_mm) in text


def test_report_plots_the_verification_against_n_when_the_result_has_it(session_dir, tmp_path):
    rows = [{"n_train": n, "n_test": 10 - n, "subsets": 3, "rms_rotation_mrad": 2.0 / np.sqrt(n),
             "rms_translation_mm": 1.0 / np.sqrt(n), "max_rotation_mrad": 3.0, "max_translation_mm": 2.0,
             "predicted_rms_rotation_mrad": 1.8 / np.sqrt(n), "predicted_rms_translation_mm": 0.9 / np.sqrt(n)}
            for n in (4, 6, 8)]

    def add_rows(result):
        result["verification"]["against_n"] = rows

    session = _copy_session(session_dir, tmp_path, add_rows)
    report = build_report(session)
    assert report.html_path == session / "report.html"
    page = _parse(report.html_path)
    assert page.figures[0] == "plot-verification-vs-n" and not page.absent and report.absent == []
    assert (session / "report-verification-vs-n.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = against_n_table({"against_n": rows})
    np.testing.assert_allclose(table["n"], [4, 6, 8])
    np.testing.assert_allclose(table["rotation_mrad"], 2.0 / np.sqrt([4, 6, 8]))  # measured, not predicted
    np.testing.assert_allclose(table["predicted_translation_mm"], 0.9 / np.sqrt([4, 6, 8]))
    # other shapes: columns with units in metres / radians; a part that could not be computed
    columns = against_n_table({"against_n": {"n": [4, 8], "rms_rotation_rad": [0.004, 0.003],
                                             "rms_translation_m": [0.001, 0.0007]}})
    np.testing.assert_allclose(columns["rotation_mrad"], [4.0, 3.0])
    np.testing.assert_allclose(columns["translation_mm"], [1.0, 0.7])
    assert against_n_table({"against_n": {"error": "too few stations"}}) is None

    def not_computed(result):
        result["verification"]["against_n"] = {"error": "10 stations are too few"}

    page = _parse(build_report(_copy_session(session_dir, tmp_path / "b", not_computed)).html_path)
    assert "not computed (10 stations are too few)" in page.absent["absent-verification-vs-n"]


def test_report_of_a_failed_station_places_it_from_the_plan(session_dir, tmp_path):
    session = _copy_session(session_dir, tmp_path)
    lines = (session / "stations.jsonl").read_text().splitlines()
    record = json.loads(lines[3])
    record.update(status="failed", reason="target not found", target2cam=None, quality=None, detection=None)
    lines.append(json.dumps(record))
    (session / "stations.jsonl").write_text("\n".join(lines) + "\n")
    result = json.loads((session / "result.json").read_text())
    with Session.open(session, readonly=True) as s:
        records = list(s.latest().values())
        metadata = s.metadata
    layout = {st["name"]: st for st in station_layout(result, metadata, records)}
    assert layout["3"]["role"] == "failed" and len(layout) == 10
    # placed through the solution: close to where the camera was measured at that station
    measured = np.linalg.inv(np.asarray(json.loads(lines[3])["target2cam"]))
    assert np.linalg.norm(layout["3"]["cam2target"][:3, 3] - measured[:3, 3]) < 0.005
    page = _parse(build_report(session).html_path)
    assert "target not found" in " ".join(page.text)


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=PLAIN_ENV)


def test_cli_report_and_forms(session_dir, tmp_path):
    session = _copy_session(session_dir, tmp_path)
    out = tmp_path / "r.html"
    run = _cli("report", session, "-o", out, "--camera-frame", "cam_optical")
    assert run.exit_code == 0, run.output
    assert f"report written to {out}" in run.output and out.is_file() and (tmp_path / "r-layout.png").is_file()
    assert "--child-frame-id cam_optical" in out.read_text()
    run = _cli("forms", session, "-f", "ros2", "--flange-frame", "flange")
    assert run.exit_code == 0, run.output
    result = json.loads((session / "result.json").read_text())
    expected = forms_from_result(result, FrameNames(flange="flange"))["ros2_static_transform_publisher"]
    assert run.output == expected + "\n"
    run = _cli("forms", session)
    assert run.exit_code == 0 and "rosrun tf2_ros" in run.output and "<joint" in run.output and "p[" in run.output
    # user errors: one line, exit 2
    (session / "result.json").unlink()
    run = _cli("report", session)
    assert run.exit_code == 2 and "hecal solve" in run.output and "Traceback" not in run.output
    run = _cli("report", tmp_path / "nowhere")
    assert run.exit_code == 2 and "no such session folder" in run.output
    run = _cli("report", session_dir, "-o", tmp_path / "r.pdf")
    assert run.exit_code == 2 and ".html" in run.output
    run = _cli("forms", session_dir, "--base-frame", "base link")
    assert run.exit_code == 2 and "not a tf frame name" in run.output


def _chromium_screenshot(page: Path, shot: Path, profile: Path, timeout_s: float = 120.0):
    assert CHROMIUM.exists(), "headless Chromium is needed: apt-get install -y chromium (.ci/run does it)"
    command = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", f"--screenshot={shot}", "--window-size=1200,4500", page.as_uri()]
    env = {**os.environ, "HOME": str(profile)}
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                               start_new_session=True)
    try:
        out, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        raise AssertionError(f"chromium did not finish the screenshot in {timeout_s} s") from None
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)  # helpers it may have left behind
        except ProcessLookupError:
            pass
    return subprocess.CompletedProcess(command, process.returncode, out, err)


def test_report_renders_in_headless_chromium(session_dir, tmp_path):
    report = build_report(_copy_session(session_dir, tmp_path), tmp_path / "report.html")
    shot = tmp_path / "shot.png"
    run = _chromium_screenshot(report.html_path, shot, tmp_path / "profile")
    assert run.returncode == 0, run.stderr.decode(errors="replace")[-2000:]
    image = _decode_png(shot.read_bytes())
    assert image.shape == (4500, 1200, 3)
    assert image.std() > 20  # not blank
    dark = np.mean(image.max(axis=2) < 100)
    assert 0.005 < dark < 0.5  # text and lines, on a light page
    # the embedded plots were decoded and drawn: matplotlib's blue bars and the orange held-out bars
    for colour in (BLUE_BGR, ORANGE_BGR):
        share = np.mean(np.all(np.abs(image.astype(int) - colour) <= 12, axis=2))
        assert share > 0.01, f"too few plot pixels of colour {colour} on the page ({share:.5f})"
    # a page whose images are missing shows none of them
    broken = tmp_path / "broken.html"
    broken.write_text(report.html_path.read_text().replace("data:image/png;base64,", "data:image/png;base64,AAAA"))
    run = _chromium_screenshot(broken, tmp_path / "broken.png", tmp_path / "profile2")
    assert run.returncode == 0
    image = _decode_png((tmp_path / "broken.png").read_bytes())
    for colour in (BLUE_BGR, ORANGE_BGR):
        assert np.mean(np.all(np.abs(image.astype(int) - colour) <= 12, axis=2)) < 0.0005


def test_report_gives_hecals_and_tsai_lenzs_predictions_as_ratios_to_the_measured_error(session_dir, tmp_path):
    result = json.loads((session_dir / "result.json").read_text())
    v = result["verification"]
    tl = v["tsai_lenz"]
    assert tl["ratio_to_measured"]["rotation"] == pytest.approx(tl["rotation_mrad"] / v["rms_rotation_mrad"])
    assert v["predicted_ratio_to_measured"]["translation"] == pytest.approx(
        v["predicted_rms_translation_mm"] / v["rms_translation_mm"])
    text = " ".join(" ".join(_parse(build_report(_copy_session(session_dir, tmp_path)).html_path).text).split())
    assert "predicted / measured: hecal " in text and "(the held-out camera pose, first order: " in text
    assert f"Tsai & Lenz {tl['ratio_to_measured']['rotation']:.3g} rotation, " in text
    assert f"{tl['ratio_to_measured']['translation']:.3g} translation (eqs. 29, 31, the error of X alone" in text

    def older(result):  # a result.json written before the predictions were added still renders
        result["verification"].pop("tsai_lenz")
        result["verification"].pop("predicted_ratio_to_measured")

    page = " ".join(" ".join(_parse(build_report(_copy_session(session_dir, tmp_path / "b", older)).html_path)
                             .text).split())
    assert "Tsai & Lenz" not in page and "predicted / measured: hecal null rotation" in page


def test_result_yaml_is_the_same_text_with_or_without_libyaml(session_dir):
    from hecal.outputs import forms

    result = json.loads((session_dir / "result.json").read_text())

    class PlainDumper(yaml.SafeDumper):
        pass

    PlainDumper.add_representer(str, forms._str_representer)
    PlainDumper.add_representer(list, forms._list_representer)
    plain = yaml.dump(forms.jsonable(result), Dumper=PlainDumper, sort_keys=False, default_flow_style=False,
                      width=120, allow_unicode=True)
    assert forms.result_yaml(result) == plain
    assert yaml.safe_load(plain)["transform"] == result["transform"]
