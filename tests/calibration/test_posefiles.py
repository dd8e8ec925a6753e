"""hecal.calibration.posefiles: every format round-trips, and every bad file is a one-line error naming it."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from _data import DATA
from scipy.spatial.transform import Rotation

from hecal.calibration.posefiles import (
    CSV_HEADER,
    PosePairs,
    detect_format,
    load_pose_pairs,
    natural_key,
    write_opencv_yaml,
    write_pose_csv,
)
from hecal.errors import BadInputError, BadInputFileError
from hecal.fakes.synthetic import random_stations
from hecal.geometry.se3 import make_transform, matrix_from_rotvec, pose_vector_from_transform

MOVEIT = DATA / "moveit-eye-to-hand" / "pose_samples.json"


@pytest.fixture
def stations():
    return random_stations(7, rng=11)


def assert_same_poses(pairs: PosePairs, st, atol=1e-12):
    assert pairs.gripper2base.shape == st.gripper2base.shape
    assert pairs.target2cam.shape == st.target2cam.shape
    np.testing.assert_allclose(pairs.gripper2base, st.gripper2base, atol=atol, rtol=0)
    np.testing.assert_allclose(pairs.target2cam, st.target2cam, atol=atol, rtol=0)


def load_error(path, **kwargs) -> str:
    """The message of the BadInputFileError that loading ``path`` raises; it must be one line."""
    with pytest.raises(BadInputFileError) as info:
        load_pose_pairs(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    return message


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def write_rows(path, rows):
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    return path


# --------------------------------------------------------------------------------------- CSV


def test_csv_round_trip_keeps_poses_and_names(tmp_path, stations):
    names = [f"st{i}" for i in range(7)]
    path = write_pose_csv(tmp_path / "poses.csv", stations.gripper2base, stations.target2cam, names)
    assert rows_of(path)[0] == CSV_HEADER
    pairs = load_pose_pairs(path)
    assert_same_poses(pairs, stations)
    assert pairs.station_names == names
    assert pairs.source == str(path)
    assert len(pairs) == 7


def test_csv_header_is_the_documented_one():
    assert ",".join(CSV_HEADER) == (
        "station,gripper2base_x_m,gripper2base_y_m,gripper2base_z_m,gripper2base_rx_rad,"
        "gripper2base_ry_rad,gripper2base_rz_rad,target2cam_x_m,target2cam_y_m,target2cam_z_m,"
        "target2cam_rx_rad,target2cam_ry_rad,target2cam_rz_rad"
    )


def test_csv_columns_in_any_order(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    order = list(reversed(range(len(CSV_HEADER))))
    shuffled = write_rows(tmp_path / "b.csv", [[row[k] for k in order] for row in rows])
    assert_same_poses(load_pose_pairs(shuffled), stations)


def test_csv_rotation_vectors_follow_the_ur_convention(tmp_path):
    # One station by hand: 90 deg about z, 1 m along x.
    row = ["s", "1", "0", "0", "0", "0", str(np.pi / 2), "0", "0", "0.5", "0", "0", "0"]
    path = write_rows(tmp_path / "one.csv", [CSV_HEADER, row])
    pairs = load_pose_pairs(path)
    expected = make_transform(matrix_from_rotvec([0, 0, np.pi / 2]), [1, 0, 0])
    np.testing.assert_allclose(pairs.gripper2base[0], expected, atol=1e-12)
    np.testing.assert_allclose(pairs.target2cam[0][:3, 3], [0, 0, 0.5])


def test_csv_in_millimetres_and_degrees_by_header(tmp_path, stations):
    g = pose_vector_from_transform(stations.gripper2base)
    c = pose_vector_from_transform(stations.target2cam)
    header = [
        h.replace("_m", "_mm").replace("_rad", "_deg") if h.startswith("target2cam") else h
        for h in CSV_HEADER
    ]
    rows = [header]
    for i, (a, b) in enumerate(zip(g, c, strict=True)):
        b = [*(b[:3] * 1000), *np.degrees(b[3:])]
        rows.append([str(i), *(repr(float(v)) for v in (*a, *b))])
    # Each column says its unit: metres for the robot, millimetres and degrees for the camera.
    pairs = load_pose_pairs(write_rows(tmp_path / "mixed.csv", rows))
    assert_same_poses(pairs, stations, atol=1e-12)


def test_csv_mm_header_and_units_mm_agree(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    rows[0] = [h.replace("_m", "_mm") for h in rows[0]]
    for row in rows[1:]:
        for k, h in enumerate(CSV_HEADER):
            if h.endswith("_m"):
                row[k] = repr(float(row[k]) * 1000)
    path = write_rows(tmp_path / "mm.csv", rows)
    assert_same_poses(load_pose_pairs(path), stations, atol=1e-12)
    # The header already says mm, so units="mm" agrees with it and changes nothing.
    assert_same_poses(load_pose_pairs(path, units="mm"), stations, atol=1e-12)


def test_csv_units_mm_against_a_metre_header_is_an_error(tmp_path, stations):
    path = write_pose_csv(tmp_path / "m.csv", stations.gripper2base, stations.target2cam)
    message = load_error(path, units="mm")
    assert "m.csv" in message and "metres" in message and "--units mm" in message


def test_csv_skips_blank_and_comment_lines(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    text = "# recorded by hand\n\n" + "\n".join(",".join(r) for r in rows) + "\n\n"
    (tmp_path / "b.csv").write_text(text)
    assert_same_poses(load_pose_pairs(tmp_path / "b.csv"), stations)


def test_csv_missing_column_names_it_and_shows_the_header(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    drop = CSV_HEADER.index("target2cam_ry_rad")
    write_rows(tmp_path / "b.csv", [r[:drop] + r[drop + 1:] for r in rows])
    message = load_error(tmp_path / "b.csv")
    assert "b.csv" in message
    assert "missing columns target2cam_ry_rad" in message
    assert ",".join(CSV_HEADER) in message


def test_csv_unknown_column_names_it(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    rows[0][1] = "gripper2base_x_inch"
    message = load_error(write_rows(tmp_path / "b.csv", rows))
    assert "unknown columns gripper2base_x_inch" in message
    assert "missing columns gripper2base_x_m" in message


def test_csv_rotation_in_metres_is_unknown(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    rows[0][4] = "gripper2base_rx_m"
    assert "unknown columns gripper2base_rx_m" in load_error(write_rows(tmp_path / "b.csv", rows))


@pytest.mark.parametrize("cell, says", [("nan", "not a finite number"), ("inf", "not a finite"),
                                        ("abc", "not a number"), ("", "not a number")])
def test_csv_bad_cell_names_line_and_column(tmp_path, stations, cell, says):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    rows[3][CSV_HEADER.index("target2cam_z_m")] = cell
    message = load_error(write_rows(tmp_path / "b.csv", rows))
    assert "b.csv, line 4, column target2cam_z_m" in message
    assert says in message


def test_csv_wrong_row_length(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam))
    rows[2] = rows[2][:-1]
    message = load_error(write_rows(tmp_path / "b.csv", rows))
    assert "b.csv, line 3: 12 fields, the header has 13" in message


def test_csv_header_only_has_no_stations(tmp_path):
    message = load_error(write_rows(tmp_path / "h.csv", [CSV_HEADER]))
    assert "h.csv holds no stations" in message


def test_csv_duplicate_station_names(tmp_path, stations):
    names = ["a", "b", "c", "b", "e", "f", "g"]
    path = write_pose_csv(tmp_path / "d.csv", stations.gripper2base, stations.target2cam, names)
    assert "'b' is used twice" in load_error(path)


def test_csv_empty_station_cell_gets_the_index(tmp_path, stations):
    rows = rows_of(write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam,
                                  list("abcdefg")))
    rows[2][0] = ""
    assert load_pose_pairs(write_rows(tmp_path / "b.csv", rows)).station_names[1] == "1"


def moveit_rows(rotation_scale=1.0, translation_scale=1.0):
    """The MoveIt stations as CSV rows (hecal header), rotation vectors and translations scaled."""
    pairs = load_pose_pairs(MOVEIT)
    rows = [list(CSV_HEADER)]
    for k in range(len(pairs)):
        values = []
        for a2b in (pairs.gripper2base[k], pairs.target2cam[k]):
            vector = pose_vector_from_transform(a2b)
            values += [*(vector[:3] * translation_scale), *(vector[3:] * rotation_scale)]
        rows.append([str(k)] + [f"{v:.9f}" for v in values])
    return rows


def renamed(rows, old, new):
    return [[c.replace(old, new) for c in rows[0]]] + rows[1:]


def test_csv_degrees_in_rad_columns_are_named_as_degrees(tmp_path):
    rows = moveit_rows(rotation_scale=180 / np.pi)
    message = load_error(write_rows(tmp_path / "deg.csv", rows))
    assert "looks like degrees" in message and "line 2" in message
    assert "gripper2base_rx_deg, gripper2base_ry_deg, gripper2base_rz_deg" in message
    # The fix as the message gives it: the same numbers under _deg headers read as the real poses.
    fixed = load_pose_pairs(write_rows(tmp_path / "fixed.csv", renamed(rows, "_rad", "_deg")))
    np.testing.assert_allclose(fixed.target2cam, load_pose_pairs(MOVEIT).target2cam, atol=1e-7)


def test_csv_rotation_angle_above_pi_is_refused_pi_itself_is_not(tmp_path):
    big = ["s", "0", "0", "0", "7", "0", "0", "0", "0", "0.5", "0", "0", "0"]
    assert "more than pi" in load_error(write_rows(tmp_path / "big.csv", [CSV_HEADER, big]))
    half_turn = ["s", "0", "0", "0", "3.141593", "0", "0", "0", "0", "0.5", "0", "0", "0"]
    pairs = load_pose_pairs(write_rows(tmp_path / "pi.csv", [CSV_HEADER, half_turn]))
    np.testing.assert_allclose(pairs.gripper2base[0][:3, :3], matrix_from_rotvec([np.pi, 0, 0]), atol=1e-6)


def test_csv_millimetres_under_metre_headers_name_the_mm_headers(tmp_path):
    rows = moveit_rows(translation_scale=1000.0)
    message = load_error(write_rows(tmp_path / "mm.csv", rows))
    assert "gripper2base_x_mm, gripper2base_y_mm, gripper2base_z_mm instead of _m" in message
    assert "--units" not in message  # a CSV header states its own unit: the flag cannot fix it
    header = [c.replace("_x_m", "_x_mm").replace("_y_m", "_y_mm").replace("_z_m", "_z_mm") for c in rows[0]]
    fixed = load_pose_pairs(write_rows(tmp_path / "fixed.csv", [header] + rows[1:]))
    np.testing.assert_allclose(fixed.gripper2base, load_pose_pairs(MOVEIT).gripper2base, atol=1e-9)


def test_pose_yaml_vector_in_degrees_is_named_as_degrees(tmp_path, stations):
    directory = tmp_path / "deg"
    directory.mkdir()
    in_degrees = [0.1, 0.0, 0.6, 10.0, -20.0, 30.0]  # 37 deg, written as degrees
    (directory / "0.yaml").write_text(yaml.safe_dump(
        {"gripper2base": stations.gripper2base[0].tolist(), "target2cam": in_degrees}))
    message = load_error(directory)
    assert "looks like degrees" in message and "qx, qy, qz, qw" in message


# -------------------------------------------------------------------------------------- JSON


def test_moveit_json_loads_as_is():
    pairs = load_pose_pairs(MOVEIT)
    raw = json.loads(MOVEIT.read_text())
    assert len(pairs) == len(raw) == 50
    np.testing.assert_allclose(pairs.gripper2base, [e[0] for e in raw], atol=1e-12)
    np.testing.assert_allclose(pairs.target2cam, [e[1] for e in raw], atol=1e-12)
    assert pairs.station_names == [str(i) for i in range(50)]


def write_json(path, stations, objects=False, names=None, scale=1.0):
    g = stations.gripper2base.copy()
    c = stations.target2cam.copy()
    g[:, :3, 3] *= scale
    c[:, :3, 3] *= scale
    if objects:
        data = [
            {"station": names[i] if names else i,
             "gripper2base": a.tolist(), "target2cam": b.tolist()}
            for i, (a, b) in enumerate(zip(g, c, strict=True))
        ]
    else:
        data = [[a.tolist(), b.tolist()] for a, b in zip(g, c, strict=True)]
    Path(path).write_text(json.dumps(data))
    return path


def test_json_pairs_and_objects_round_trip(tmp_path, stations):
    assert_same_poses(load_pose_pairs(write_json(tmp_path / "p.json", stations)), stations)
    names = [f"pose_{i}" for i in range(7)]
    pairs = load_pose_pairs(write_json(tmp_path / "o.json", stations, objects=True, names=names))
    assert_same_poses(pairs, stations)
    assert pairs.station_names == names


def test_json_in_millimetres(tmp_path, stations):
    path = write_json(tmp_path / "mm.json", stations, scale=1000.0)
    assert_same_poses(load_pose_pairs(path, units="mm"), stations, atol=1e-12)
    # Read as metres, the translations are 1000 times too long: the loader keeps them as given.
    raw = load_pose_pairs(path)
    np.testing.assert_allclose(raw.target2cam[:, :3, 3], stations.target2cam[:, :3, 3] * 1000)


@pytest.mark.parametrize(
    "text, says",
    [
        ("[[1, 2", "line 1: not valid JSON"),
        ("this is not json", "not valid JSON"),
        ('{"gripper2base": []}', "expected a JSON list of stations"),
        ("[]", "holds no stations"),
        ("[[1, 2, 3]]", "entry 0: expected [gripper2base, target2cam]"),
        ('[{"gripper2base": 1}]', "missing keys target2cam"),
        ("[[[[1,0,0,0],[0,1,0,0],[0,0,1,0]], [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]]]",
         "gripper2base of station 0 is not a 4x4 list"),
        ('[[[[1,0,0,0],[0,1,0,0],[0,0,1,"a"],[0,0,0,1]], '
         "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]]]", "not a 4x4 list of numbers"),
        ("[[[[1,0,0,0],[0,1,0,0],[0,0,1,NaN],[0,0,0,1]], "
         "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]]]", "gripper2base of station 0 contains NaN"),
        ("[[[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "
         "[[1,0.5,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]]]", "not orthonormal"),
        ("[[[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "
         "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]]]]", "is it transposed?"),
    ],
)
def test_json_bad_files(tmp_path, text, says):
    path = tmp_path / "bad.json"
    path.write_text(text)
    message = load_error(path)
    assert str(path) in message
    assert says in message


def test_json_unknown_key_is_an_error(tmp_path, stations):
    data = json.loads(write_json(tmp_path / "o.json", stations, objects=True).read_text())
    data[2]["target2camera"] = data[2].pop("target2cam")
    (tmp_path / "o.json").write_text(json.dumps(data))
    message = load_error(tmp_path / "o.json")
    assert "entry 2" in message and "unknown keys target2camera" in message


def test_non_orthonormal_rotation_names_the_station(tmp_path, stations):
    names = [f"n{i}" for i in range(7)]
    path = write_json(tmp_path / "o.json", stations, objects=True, names=names)
    data = json.loads(path.read_text())
    data[4]["target2cam"][0][0] *= 1.1  # a scale folded into the rotation block
    path.write_text(json.dumps(data))
    message = load_error(path)
    assert "o.json, entry 4" in message
    assert "target2cam of station n4" in message and "not orthonormal" in message


# ------------------------------------------------------------------------------- OpenCV YAML


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".xml"])
def test_opencv_round_trip(tmp_path, stations, suffix):
    names = ["2", "10", "a b", "yes", "1e3", "x:y", "last"]
    path = write_opencv_yaml(tmp_path / f"poses{suffix}", stations.gripper2base,
                             stations.target2cam, names)
    assert detect_format(path) == "opencv-yaml"
    pairs = load_pose_pairs(path)
    assert_same_poses(pairs, stations, atol=1e-14)  # doubles are written exactly
    assert pairs.station_names == names
    assert_same_poses(load_pose_pairs(path, format="opencv-yaml"), stations, atol=1e-14)


def test_opencv_layout_is_what_the_docs_say(tmp_path, stations):
    path = write_opencv_yaml(tmp_path / "p.yaml", stations.gripper2base, stations.target2cam)
    text = path.read_text()
    assert text.startswith("%YAML")
    assert text.count("!!opencv-matrix") == 14
    assert "gripper2base:" in text and "target2cam:" in text and "station_names:" in text


def test_opencv_in_millimetres(tmp_path, stations):
    g, c = stations.gripper2base.copy(), stations.target2cam.copy()
    g[:, :3, 3] *= 1000
    c[:, :3, 3] *= 1000
    path = write_opencv_yaml(tmp_path / "mm.yaml", g, c)
    assert_same_poses(load_pose_pairs(path, units="mm"), stations, atol=1e-12)


def test_opencv_without_names_gets_indices(tmp_path, stations):
    import cv2

    path = tmp_path / "bare.yaml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, stack in (("gripper2base", stations.gripper2base),
                        ("target2cam", stations.target2cam)):
        storage.startWriteStruct(name, cv2.FileNode_SEQ)
        for m in stack:
            storage.write("", m)
        storage.endWriteStruct()
    storage.release()
    pairs = load_pose_pairs(path)
    assert pairs.station_names == [str(i) for i in range(7)]
    assert_same_poses(pairs, stations, atol=1e-14)


def test_opencv_bad_files(tmp_path, stations):
    import cv2

    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("%YAML:1.0\n---\ngripper2base: [\n")
    assert "not a readable OpenCV FileStorage file" in load_error(garbage)

    only = tmp_path / "only.yaml"
    storage = cv2.FileStorage(str(only), cv2.FILE_STORAGE_WRITE)
    storage.startWriteStruct("gripper2base", cv2.FileNode_SEQ)
    storage.write("", np.eye(4))
    storage.endWriteStruct()
    storage.release()
    assert "no 'target2cam' sequence" in load_error(only)

    g = stations.gripper2base
    uneven = write_opencv_yaml(tmp_path / "uneven.yaml", g, stations.target2cam)
    text = uneven.read_text()
    start = text.index("target2cam:")
    end = text.index("   - !!opencv-matrix", text.index("!!opencv-matrix", start) + 1)
    uneven.write_text(text[:start + len("target2cam:\n")] + text[end:])
    assert "7 gripper2base matrices but 6 target2cam matrices" in load_error(uneven)

    plain = tmp_path / "plain.yaml"
    plain.write_text("gripper2base: 1\n")
    message = load_error(plain)
    assert "not an OpenCV FileStorage file" in message and "pose-yaml" in message


def test_write_opencv_yaml_needs_a_known_suffix(tmp_path, stations):
    from hecal.errors import BadInputError

    with pytest.raises(BadInputError, match="must end .yaml, .yml or .xml"):
        write_opencv_yaml(tmp_path / "p.txt", stations.gripper2base, stations.target2cam)


# --------------------------------------------------------------------------------- pose YAML


def quaternion_mapping(a2b, scale=1.0):
    q = Rotation.from_matrix(a2b[:3, :3]).as_quat()  # x, y, z, w
    # Keys in a scrambled order: they are read by name.
    values = dict(zip(("x", "y", "z"), (a2b[:3, 3] * scale).tolist(), strict=True))
    values.update(zip(("qx", "qy", "qz", "qw"), q.tolist(), strict=True))
    return {k: values[k] for k in ("qw", "z", "qx", "x", "qz", "y", "qy")}


def write_pose_dir(directory, stations, names, scale=1.0):
    directory.mkdir(exist_ok=True)
    for k, name in enumerate(names):
        vector = pose_vector_from_transform(stations.target2cam[k])
        vector[:3] *= scale
        data = {"gripper2base": quaternion_mapping(stations.gripper2base[k], scale),
                "target2cam": vector.tolist(), "stamp": "ignored"}
        (directory / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return directory


def test_pose_yaml_directory_sorted_naturally(tmp_path, stations):
    names = ["st1", "st2", "st10", "st11", "st20", "st100", "st101"]
    # Written in a scrambled order; read back in natural order.
    order = [3, 0, 6, 2, 5, 1, 4]
    write_pose_dir(tmp_path / "poses", _subset(stations, order), [names[k] for k in order])
    (tmp_path / "poses" / "notes.txt").write_text("not a station")
    pairs = load_pose_pairs(tmp_path / "poses")
    assert pairs.station_names == names
    assert_same_poses(pairs, stations)
    assert detect_format(tmp_path / "poses") == "pose-yaml"


def _subset(stations, order):
    class S:
        gripper2base = stations.gripper2base[order]
        target2cam = stations.target2cam[order]
    return S


def test_pose_yaml_matrices_station_key_and_yml(tmp_path, stations):
    directory = tmp_path / "d"
    directory.mkdir()
    for k in range(7):
        data = {"station": f"pose-{k}", "gripper2base": stations.gripper2base[k].tolist(),
                "target2cam": quaternion_mapping(stations.target2cam[k])}
        (directory / f"{k}.yml").write_text(yaml.safe_dump(data))
    pairs = load_pose_pairs(directory, format="pose-yaml")
    assert pairs.station_names == [f"pose-{k}" for k in range(7)]
    assert_same_poses(pairs, stations)


def test_pose_yaml_in_millimetres(tmp_path, stations):
    write_pose_dir(tmp_path / "mm", stations, [str(k) for k in range(7)], scale=1000.0)
    assert_same_poses(load_pose_pairs(tmp_path / "mm", units="mm"), stations, atol=1e-12)


def test_pose_yaml_bad_files(tmp_path, stations):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("nothing here")
    assert "no .yaml or .yml files" in load_error(empty)

    def one(name, data):
        directory = tmp_path / name
        directory.mkdir()
        (directory / "3.yaml").write_text(data if isinstance(data, str) else yaml.safe_dump(data))
        message = load_error(directory)
        assert str(directory / "3.yaml") in message
        return message

    good_g = stations.gripper2base[0].tolist()
    good_c = pose_vector_from_transform(stations.target2cam[0]).tolist()
    assert "no target2cam" in one("missing", {"gripper2base": good_g})
    assert "it holds a single pose" in one(
        "single", {"x": 0, "y": 0, "z": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1})
    assert "not valid YAML" in one("syntax", "gripper2base: [1, 2\n")
    assert "expected a mapping" in one("list", "- 1\n- 2\n")
    assert "3.yaml is empty" in one("blank", "\n")
    bad_q = quaternion_mapping(stations.gripper2base[0])
    bad_q["qw"] += 0.5
    assert "not a unit quaternion" in one("norm", {"gripper2base": bad_q, "target2cam": good_c})
    typo = quaternion_mapping(stations.gripper2base[0])
    typo["qW"] = typo.pop("qw")
    message = one("typo", {"gripper2base": typo, "target2cam": good_c})
    assert "misses keys qw" in message and "unknown keys qW" in message
    assert "not a finite number" in one(
        "nan", {"gripper2base": good_g, "target2cam": [0, 0, float("nan"), 0, 0, 0]})
    assert "not a number" in one(
        "text", {"gripper2base": good_g, "target2cam": [0, 0, "a", 0, 0, 0]})
    assert "must be a pose vector" in one(
        "short", {"gripper2base": good_g, "target2cam": [0, 0, 1]})


def test_natural_key():
    names = ["10.yaml", "2.yaml", "b1", "a10", "a9", "A1"]
    assert sorted(names, key=natural_key) == ["2.yaml", "10.yaml", "A1", "a9", "a10", "b1"]


# ------------------------------------------------------------------------- detection, errors


def test_detect_format_from_content(tmp_path, stations):
    csv_path = write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam)
    (tmp_path / "a.txt").write_text(csv_path.read_text())
    assert detect_format(tmp_path / "a.txt") == "csv"
    assert_same_poses(load_pose_pairs(tmp_path / "a.txt"), stations)
    (tmp_path / "b.dat").write_text(write_json(tmp_path / "b.json", stations).read_text())
    assert detect_format(tmp_path / "b.dat") == "json"
    yaml_text = write_opencv_yaml(tmp_path / "c.yaml", stations.gripper2base,
                                  stations.target2cam).read_text()
    (tmp_path / "c.cfg").write_text(yaml_text)
    assert detect_format(tmp_path / "c.cfg") == "opencv-yaml"
    (tmp_path / "d.txt").write_text("hello\n")
    assert "cannot tell its format" in load_error(tmp_path / "d.txt")


def test_missing_empty_and_misdirected_paths(tmp_path, stations):
    assert "no such file or directory" in load_error(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("")
    assert "empty.csv is empty" in load_error(tmp_path / "empty.csv")
    (tmp_path / "blank.json").write_text("  \n\n")
    assert "blank.json is empty" in load_error(tmp_path / "blank.json")
    csv_path = write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam)
    assert "pose-yaml expects a directory" in load_error(csv_path, format="pose-yaml")
    assert "is a directory" in load_error(tmp_path, format="csv")
    assert "not valid JSON" in load_error(csv_path, format="json")
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00\x81garbage")
    assert "not a UTF-8 text file" in load_error(tmp_path / "bin.csv")


def test_bad_arguments_are_errors(tmp_path, stations):
    from hecal.errors import BadInputError

    path = write_pose_csv(tmp_path / "a.csv", stations.gripper2base, stations.target2cam)
    with pytest.raises(BadInputError, match="units 'km' are unknown"):
        load_pose_pairs(path, units="km")
    with pytest.raises(BadInputError, match="format 'xls' is unknown"):
        load_pose_pairs(path, format="xls")
    with pytest.raises(BadInputError, match="station names for"):
        write_pose_csv(tmp_path / "b.csv", stations.gripper2base, stations.target2cam, ["a"])
    with pytest.raises(BadInputError, match="target2cam poses"):
        write_pose_csv(tmp_path / "b.csv", stations.gripper2base, stations.target2cam[:3])


def test_writers_name_an_unwritable_path(tmp_path, stations):
    target = tmp_path / "no" / "such"
    for write, name in ((write_pose_csv, "p.csv"), (write_opencv_yaml, "p.yaml")):
        with pytest.raises(BadInputFileError, match="does not exist"):
            write(target / name, stations.gripper2base, stations.target2cam)


def test_metres_written_as_millimetres_are_refused_with_the_unit_hint():
    from hecal.calibration.pipeline import calibrate
    from hecal.fakes.synthetic import random_stations

    stations = random_stations(8, rng=1)
    flange, board = stations.gripper2base.copy(), stations.target2cam.copy()
    flange[:, :3, 3] *= 1e-3  # metres under _mm headers: every distance 1000 times too short, on both sides
    board[:, :3, 3] *= 1e-3
    with pytest.raises(BadInputError, match="the flange is at most .* mm from the base and the target at most .* mm "
                                            "from the camera at every station.*give them as metres"):
        calibrate(flange, board)
