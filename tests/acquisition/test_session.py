"""hecal.acquisition.session: a session folder is complete after every station, survives kills, and resumes."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

import hecal
from hecal import calibrate
from hecal.acquisition.session import (
    SESSION_SCHEMA_VERSION,
    Session,
    SessionLockedError,
    is_session,
    station_record,
)
from hecal.errors import BadInputError, BadInputFileError
from hecal.fakes.synthetic import random_stations
from hecal.geometry.se3 import pose_vector_from_transform
from hecal.vision.detect import Detection
from hecal.vision.pose import PoseEstimate
from hecal.vision.targets import load_target

REPO = Path(__file__).resolve().parents[2]
TARGET = {"type": "charuco", "columns": 5, "rows": 7, "square_size_m": 0.04, "marker_size_m": 0.03,
          "dictionary": "DICT_5X5_100"}


def metadata(n_stations: int = 4, **more) -> dict:
    plan = np.zeros((n_stations, 6))
    plan[:, 0] = np.linspace(0.3, 0.5, n_stations)
    return {
        "drivers": {"arm": "sim://arm", "camera": "sim://camera"},
        "setup": "eye-in-hand",
        "plan": plan,  # numpy: must serialise
        "target": TARGET,
        "intrinsics": {"camera_matrix": np.array([[900.0, 0, 640], [0, 900, 400], [0, 0, 1]]),
                       "dist": np.zeros(5), "size": (1280, 800)},
        "thresholds": {"max_rms_px": np.float32(1.5), "min_points": np.int64(6)},
        **more,
    }


def one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text and text
    return text


def fake_detection(n: int = 12, seed: int = 0) -> Detection:
    rng = np.random.default_rng(seed)
    ids = np.sort(rng.choice(24, size=n, replace=False)).astype(np.int32)
    return Detection(ids, rng.uniform(0, 800, size=(n, 2)).astype(np.float32), np.zeros((n, 3)), (1280, 800), 9)


def fake_estimate(target2cam: np.ndarray) -> PoseEstimate:
    return PoseEstimate(target2cam=target2cam, rms_px=np.float64(0.21), ambiguity=np.inf, alternative=None,
                        covariance=np.diag([1e-6] * 3 + [1e-8] * 3), points=12, coverage=np.float64(0.3),
                        residuals_px=np.zeros((12, 2)))


def ok_record(stations, i: int, **kw) -> dict:
    return station_record(i, gripper2base=stations.gripper2base[i], target2cam=stations.target2cam[i], **kw)


def lines_of(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


@pytest.fixture
def stations():
    return random_stations(6, rng=3)


# ------------------------------------------------------------------------------ round trip


def test_create_append_open_round_trip(tmp_path, stations):
    folder = tmp_path / "run1"
    image = np.random.default_rng(1).integers(0, 256, size=(80, 120, 3), dtype=np.uint8)
    detection = fake_detection()
    with Session.create(folder, metadata()) as session:
        assert (folder / ".lock").is_file() and (folder / "frames").is_dir() and is_session(folder)
        frame = session.save_frame(0, image)
        assert frame == "frames/station-0000.png"
        first = session.append_station(station_record(
            0, gripper2base=stations.gripper2base[0], frame=frame, detection=detection,
            estimate=fake_estimate(stations.target2cam[0]),
            timings_s={"move": 1.5, "settle": np.float64(0.4), "grab": 0.05, "detect": 0.02, "write": 0.01},
            joints_rad=np.arange(6) * 0.1,
        ))
        session.append_station(station_record(1, reason="target not found", gripper2base=stations.gripper2base[1]))
    assert not (folder / ".lock").exists()

    # The files themselves: plain YAML and JSON, no NaN / Infinity anywhere.
    header = yaml.safe_load((folder / "session.yaml").read_text())
    assert header["schema_version"] == SESSION_SCHEMA_VERSION == 1
    assert header["hecal_version"] == hecal.__version__
    assert datetime.fromisoformat(header["started_utc"]).utcoffset().total_seconds() == 0
    assert header["intrinsics"]["size"] == [1280, 800]
    raw = lines_of(folder / "stations.jsonl")
    assert len(raw) == 2
    for line in raw:
        json.loads(line, parse_constant=lambda c: pytest.fail(f"{c} in stations.jsonl"))

    session = Session.open(folder)
    try:
        assert session.repaired is None and session.warnings == []
        assert session.metadata["plan"] == metadata()["plan"].tolist()
        assert session.metadata["thresholds"] == {"max_rms_px": 1.5, "min_points": 6}
        assert session.metadata["target"] == TARGET
        assert session.schema_version == 1 and session.hecal_version == hecal.__version__
        assert session.records == [first, session.records[1]]
        r0, r1 = session.records
        assert list(r0)[:13] == ["index", "status", "reason", "final", "time_utc", "gripper2base",
                                 "gripper2base_pose_m_rad", "joints_rad", "frame", "detection", "target2cam",
                                 "quality", "timings_s"]
        assert r0["status"] == "ok" and r0["reason"] is None and r0["joints_rad"] == pytest.approx(np.arange(6) * 0.1)
        np.testing.assert_array_equal(r0["gripper2base"], stations.gripper2base[0])
        np.testing.assert_allclose(r0["gripper2base_pose_m_rad"], pose_vector_from_transform(stations.gripper2base[0]),
                                   atol=1e-15)
        np.testing.assert_array_equal(r0["target2cam"], stations.target2cam[0])
        assert r0["detection"]["ids"] == detection.ids.tolist()
        np.testing.assert_array_equal(r0["detection"]["image_points_px"], detection.image_points)
        assert r0["detection"]["image_size_px"] == [1280, 800] and r0["detection"]["markers"] == 9
        assert r0["quality"]["ambiguity"] is None  # inf -> null
        assert r0["quality"]["rms_px"] == pytest.approx(0.21)
        assert r0["timings_s"]["settle"] == 0.4
        datetime.fromisoformat(r0["time_utc"])
        assert r1["status"] == "failed" and r1["reason"] == "target not found" and r1["final"] is True
        assert r1["target2cam"] is None and r1["gripper2base"] is not None
        np.testing.assert_array_equal(cv2.imread(str(session.path(r0["frame"])), cv2.IMREAD_UNCHANGED), image)
        # Appending after a resume continues the same file.
        session.append_station(ok_record(stations, 2))
    finally:
        session.close()
    assert [r["index"] for r in Session.open(folder, readonly=True).records] == [0, 1, 2]


def test_each_station_is_on_disk_when_append_returns(tmp_path, stations):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()) as writer:
        for i in range(4):
            writer.append_station(ok_record(stations, i))
            # A second reader, while the writer still holds the lock, sees every station so far.
            reader = Session.open(folder, readonly=True)
            assert [r["index"] for r in reader.records] == list(range(i + 1))
            assert reader.repaired is None
            assert (folder / "stations.jsonl").read_bytes().endswith(b"\n")
        with pytest.raises(BadInputError, match="read-only"):
            reader.append_station(ok_record(stations, 5))


def test_station_record_rules(stations):
    with pytest.raises(BadInputError, match="has no target2cam.*failed station"):
        station_record(0, gripper2base=stations.gripper2base[0])
    with pytest.raises(BadInputError, match="integer >= 0"):
        station_record(-1, reason="x")
    with pytest.raises(BadInputError, match="record fields"):
        station_record(0, reason="x", status="ok")
    with pytest.raises(BadInputError, match="non-empty"):
        station_record(0, reason=" ")
    bad = stations.gripper2base[0].copy()
    bad[3] = [0, 0, 1, 1]
    with pytest.raises(BadInputError, match="last row"):
        station_record(0, gripper2base=bad, target2cam=stations.target2cam[0])
    record = station_record(np.int64(4), reason="unreachable", final=False, quality={"rms_px": np.nan})
    assert record["index"] == 4 and record["final"] is False and record["quality"] == {"rms_px": None}
    json.dumps(record, allow_nan=False)


def test_write_result_is_atomic_json(tmp_path):
    with Session.create(tmp_path / "s", metadata()) as session:
        path = session.write_result({"transform": np.eye(4), "rms": np.nan})
        assert json.loads(path.read_text()) == {"transform": np.eye(4).tolist(), "rms": None}
        assert not [p for p in path.parent.iterdir() if p.name.startswith(".tmp-")]
        for name in ("stations.jsonl", "../x.json", "", ".lock"):
            with pytest.raises(BadInputError, match="plain file name"):
                session.write_result({}, name)


# --------------------------------------------------------------------------- torn lines


def test_torn_last_line_is_cut_off_and_kept(tmp_path, stations):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()) as session:
        for i in range(3):
            session.append_station(ok_record(stations, i))
    path = folder / "stations.jsonl"
    good = path.read_bytes()
    partial = (json.dumps(ok_record(stations, 3)) + "\n").encode()[:150]
    path.write_bytes(good + partial)

    # A reader does not touch the file.
    reader = Session.open(folder, readonly=True)
    assert [r["index"] for r in reader.records] == [0, 1, 2]
    assert "station 3" in reader.repaired and "skipped" in reader.repaired
    assert path.read_bytes() == good + partial

    with Session.open(folder) as session:
        assert "station 3" in session.repaired and "cut off mid-write" in session.repaired
        assert "will be redone" in session.repaired and session.repaired in session.warnings
        assert [r["index"] for r in session.records] == [0, 1, 2]
        assert path.read_bytes() == good
        assert (folder / "stations.jsonl.torn").read_bytes() == partial + b"\n"
        assert session.remaining() == [3]
        session.append_station(ok_record(stations, 3))
    assert [json.loads(line)["index"] for line in lines_of(path)] == [0, 1, 2, 3]
    assert Session.open(folder, readonly=True).repaired is None


@pytest.mark.parametrize("tail", [b'{"index":3,"status":"o\n', b"\0" * 64, b'{"index":3,"stat\xff\xfe'])
def test_garbled_or_zero_filled_tail_is_repaired(tmp_path, stations, tail):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()) as session:
        session.append_station(ok_record(stations, 0))
    path = folder / "stations.jsonl"
    good = path.read_bytes()
    path.write_bytes(good + tail)
    with Session.open(folder) as session:
        assert session.repaired and [r["index"] for r in session.records] == [0]
        assert path.read_bytes() == good


def test_corrupt_middle_line_is_an_error_naming_it(tmp_path, stations):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()) as session:
        for i in range(3):
            session.append_station(ok_record(stations, i))
    path = folder / "stations.jsonl"
    lines = lines_of(path)
    lines[1] = lines[1][:40]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(BadInputFileError) as exc:
        Session.open(folder)
    assert "stations.jsonl, line 2: not valid JSON" in one_line(exc)
    assert not (folder / ".lock").exists()  # a failed open releases the lock
    lines[1] = json.dumps({"index": 1, "status": "maybe"})
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(BadInputFileError, match="line 2: status is 'maybe'"):
        Session.open(folder, readonly=True)


KILLED_CHILD = """
import json, os, sys, time
import numpy as np
from hecal.acquisition.session import Session, station_record
folder, start, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
session = Session.create(folder, {"setup": "eye-in-hand"}) if start == 0 else Session.open(folder)
print(json.dumps(session.warnings), flush=True)
real_write, done = os.write, []
def write(fd, data):  # "tear": a slow disk that takes part of the 4th line, then hangs until the kill
    if mode == "tear" and len(done) == 3 and len(data) > 50000:
        n = real_write(fd, data[:20000])
        print("tearing", flush=True)
        time.sleep(60)
        return n
    return real_write(fd, data)
os.write = write
rng = np.random.default_rng(start)
g = np.eye(4)
for i in session.remaining(100000):
    g[:3, 3] = rng.normal(size=3)
    blob = {"ids": list(range(3000)), "image_points_px": rng.uniform(0, 1000, (3000, 2))}
    session.append_station(station_record(i, gripper2base=g, target2cam=np.eye(4), blob=blob))
    done.append(i)
    print(i, flush=True)
"""


def test_killed_writer_loses_at_most_the_station_in_progress(tmp_path):
    """SIGKILL a child appending ~100 kB records in a loop, at a random moment and mid-line,
    resuming each time: every acknowledged station survives, at most the one in progress is lost."""
    folder = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    acknowledged = -1
    for round_, (mode, wait) in enumerate((("random", 5), ("tear", 3), ("random", 9), ("random", 4))):
        proc = subprocess.Popen([sys.executable, "-c", KILLED_CHILD, str(folder), str(acknowledged + 1), mode],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            warnings = json.loads(proc.stdout.readline() or "null")
            assert warnings is not None, proc.stderr.read()
            assert any("no longer running (stale lock)" in w for w in warnings) == (round_ > 0)
            if round_ == 2:  # the tear of round 1 was cut off
                assert any("was cut off mid-write" in w for w in warnings), warnings
            for _ in range(wait):
                line = proc.stdout.readline()
                assert line, proc.stderr.read()
                acknowledged = int(line)
            if mode == "tear":
                assert proc.stdout.readline() == "tearing\n"
            else:
                time.sleep(0.002 * round_)
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait()
        acknowledged = max([acknowledged, *(int(w) for w in proc.stdout.read().split() if w.isdigit())])
        assert (folder / ".lock").exists()  # killed: the lock stays behind, stale

        reader = Session.open(folder, readonly=True)
        indices = [r["index"] for r in reader.records]
        assert indices == list(range(len(indices)))
        assert acknowledged + 1 <= len(indices) <= acknowledged + 2, (acknowledged, len(indices))
        for record in reader.records:
            assert len(record["blob"]["image_points_px"]) == 3000
        if mode == "tear":
            assert len(indices) == acknowledged + 1 and f"station {acknowledged + 1}" in reader.repaired
        acknowledged = len(indices) - 1

    with Session.open(folder) as session:  # cuts off a torn line if the last kill left one
        assert any("no longer running" in w for w in session.warnings)
        assert session.remaining(acknowledged + 1) == []
    assert [json.loads(line)["index"] for line in lines_of(folder / "stations.jsonl")] == list(range(acknowledged + 1))


# --------------------------------------------------------------------------- refusals


def test_newer_schema_is_refused(tmp_path):
    folder = tmp_path / "s"
    Session.create(folder, metadata()).close()
    data = yaml.safe_load((folder / "session.yaml").read_text())
    data.update(schema_version=2, hecal_version="9.1.0")
    (folder / "session.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(BadInputFileError) as exc:
        Session.open(folder)
    assert one_line(exc).endswith(
        "session.yaml was written by hecal 9.1.0 with session schema 2; this hecal "
        f"({hecal.__version__}) reads up to 1: upgrade hecal"
    )


@pytest.mark.parametrize("text, match", [
    ("", "session.yaml is empty: the session file is damaged"),
    ("schema_version: [1\n", "line 2: not valid YAML"),
    ("- 1\n- 2\n", "found list"),
    ("hecal_version: 0.1.0\n", "schema_version is None"),
    ("schema_version: one\n", "schema_version is 'one'"),
])
def test_garbled_session_yaml(tmp_path, text, match):
    (tmp_path / "session.yaml").write_text(text)
    with pytest.raises(BadInputFileError, match=match) as exc:
        Session.open(tmp_path)
    one_line(exc)


def test_not_a_session_folder_is_refused(tmp_path):
    other = tmp_path / "photos"
    other.mkdir()
    (other / "a.png").write_bytes(b"x")
    with pytest.raises(BadInputFileError, match="is not empty and is not a hecal session: give a new or empty"):
        Session.create(other, metadata())
    with pytest.raises(BadInputFileError, match=r"is not a hecal session \(no session.yaml\)") as exc:
        Session.open(other)
    one_line(exc)
    with pytest.raises(BadInputFileError, match="no such session folder"):
        Session.open(tmp_path / "missing")
    with pytest.raises(BadInputFileError, match="is a file"):
        Session.create(other / "a.png", metadata())
    assert not (other / ".lock").exists()

    session_dir = tmp_path / "s"
    Session.create(session_dir, metadata()).close()
    with pytest.raises(BadInputFileError) as refused:
        Session.create(session_dir, metadata())
    # the command it prints is the one that carries on
    assert str(refused.value).startswith(f"{session_dir} already holds a hecal session: carry on with "
                                         f"hecal handeye --resume --output {session_dir}, or give a new folder")
    (session_dir / "session.yaml").unlink()  # deleted by hand: the records and frames are still there
    for attempt in (lambda: Session.open(session_dir), lambda: Session.create(session_dir, metadata()),
                    lambda: is_session(session_dir)):
        with pytest.raises(BadInputFileError, match=f"session.yaml is missing in {session_dir}, which holds a "
                                                    "session's stations.jsonl and frames/") as exc:
            attempt()
        one_line(exc)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert not is_session(empty)
    Session.create(empty, metadata()).close()  # an existing empty folder is fine
    with pytest.raises(BadInputError, match="may not set schema_version"):
        Session.create(tmp_path / "t", {"schema_version": 3})


def test_resume_needs_the_same_setup_plan_and_target(tmp_path, stations):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()) as session:
        session.check_resumable(metadata(noise={"x": 1}))  # other keys may change
        with pytest.raises(BadInputError, match="different plan: resume it with the same"):
            session.check_resumable(metadata(n_stations=5))
        session.append_station(ok_record(stations, 0))
    with Session.create(folder, metadata(), resume=True) as session:
        assert session.remaining() == [1, 2, 3]
    with pytest.raises(BadInputError, match="different setup, target"):
        Session.create(folder, metadata(setup="eye-to-hand", target={**TARGET, "rows": 9}), resume=True)
    assert not (folder / ".lock").exists()
    with pytest.raises(BadInputFileError, match="not a hecal session"):
        Session.create(tmp_path, metadata(), resume=True)


# --------------------------------------------------------------------------- resume


def test_finished_indices_for_resume(tmp_path, stations):
    folder = tmp_path / "s"
    with Session.create(folder, metadata(n_stations=6)) as session:
        session.append_station(ok_record(stations, 0))
        session.append_station(station_record(1, reason="target not found"))  # final: not redone
        session.append_station(station_record(2, reason="interrupted by Ctrl-C", final=False))  # redone
        session.append_station(station_record(4, reason="protective stop", final=False))
        session.append_station(ok_record(stations, 4))  # redone later: the last record counts
        # 3 and 5: never recorded
    session = Session.open(folder)
    try:
        assert session.finished_indices() == {0, 1, 4}
        assert session.remaining() == [2, 3, 5]
        assert session.remaining(4) == [2, 3]
        assert [r["index"] for r in session.ok_records()] == [0, 4]
        assert [r["index"] for r in session.failed_records()] == [1, 2]
        assert session.pose_pairs().station_names == ["0", "4"]
    finally:
        session.close()


def recorded_session(folder, stations, n: int = 4) -> list[bytes]:
    """A session of ``n`` ok stations, each with its frame and detection; returns the frames' bytes."""
    image = np.random.default_rng(1).integers(0, 255, size=(800, 1280), dtype=np.uint8)
    with Session.create(folder, metadata()) as session:
        for i in range(n):
            frame = session.save_frame(i, image)
            session.append_station(ok_record(stations, i, frame=frame, detection=fake_detection(seed=i)))
    return [(folder / "frames" / f"station-{i:04d}.png").read_bytes() for i in range(n)]


def test_intact_session_and_one_unrecorded_frame_resume_without_complaint(tmp_path, stations):
    folder = tmp_path / "s"
    recorded_session(folder, stations)
    with Session.create(folder, metadata(), resume=True) as session:
        assert session.damage() == ([], [])
        # a crash between a frame and its record leaves one frame without a record: resume redoes it
        session.save_frame(3, np.zeros((800, 1280), np.uint8))
    lines = (folder / "stations.jsonl").read_text().splitlines()
    (folder / "stations.jsonl").write_text("\n".join(lines[:3]) + "\n")
    with Session.create(folder, metadata(), resume=True) as session:
        assert session.damage() == ([], [])
        assert session.remaining() == [3]


def test_resume_refuses_a_session_whose_records_are_lost_and_force_keeps_the_frames(tmp_path, stations):
    folder = tmp_path / "s"
    frames = recorded_session(folder, stations)
    (folder / "stations.jsonl").unlink()
    with pytest.raises(BadInputFileError) as info:
        Session.create(folder, metadata(), resume=True)
    message = one_line(info)
    assert "evidence is damaged: stations.jsonl is missing but frames/ holds 4 frame(s)" in message
    assert f"hecal handeye --resume --output {folder} --force" in message
    assert not (folder / "stations.jsonl").exists() and not (folder / ".lock").exists()  # left as found
    with Session.open(folder, readonly=True) as session:  # what --resume checks before it connects or asks
        with pytest.raises(BadInputFileError, match="evidence is damaged"):
            session.check_evidence()
        session.check_evidence(force=True)
    assert not list(folder.glob("set-aside-*"))  # a read-only look moves nothing
    with Session.create(folder, metadata(), resume=True, force=True) as session:
        assert session.remaining() == [0, 1, 2, 3]
        assert any("resumed anyway" in w for w in session.warnings)
        session.save_frame(0, np.zeros((800, 1280), np.uint8))  # re-shooting overwrites nothing recorded
    kept = sorted(folder.glob("set-aside-*/station-*.png"))
    assert [p.read_bytes() for p in kept] == frames


def test_resume_refuses_missing_damaged_and_resized_frames(tmp_path, stations):
    folder = tmp_path / "s"
    recorded_session(folder, stations)
    frames = folder / "frames"
    (frames / "station-0001.png").unlink()
    (frames / "station-0002.png").write_bytes((frames / "station-0002.png").read_bytes()[:200])
    ok, small = cv2.imencode(".png", np.zeros((400, 640), np.uint8))
    (frames / "station-0003.png").write_bytes(small.tobytes())
    with pytest.raises(BadInputFileError) as info:
        Session.create(folder, metadata(), resume=True)
    message = one_line(info)
    for text in ("station 1's frame frames/station-0001.png is missing",
                 "station 2's frame frames/station-0002.png is damaged (not a readable PNG)",
                 "station 3's frame frames/station-0003.png is 640x400 px, recorded as 1280x800"):
        assert text in message
    assert "station 0" not in message
    # lines lost from stations.jsonl leave several frames without a record
    (folder / "stations.jsonl").write_text((folder / "stations.jsonl").read_text().splitlines()[0] + "\n")
    with Session.open(folder, readonly=True) as session:
        problems, unrecorded = session.damage()
    assert any("2 frames have no station record (station-0002.png, station-0003.png)" in p for p in problems)
    assert [p.name for p in unrecorded] == ["station-0002.png", "station-0003.png"]


def test_a_frame_with_one_byte_changed_is_damaged(tmp_path, stations):
    folder = tmp_path / "s"
    recorded_session(folder, stations)
    path = folder / "frames" / "station-0001.png"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside the image data: the size still reads, a chunk's checksum does not
    path.write_bytes(bytes(data))
    with Session.open(folder, readonly=True) as session:
        problems, _ = session.damage()
    assert problems == ["station 1's frame frames/station-0001.png is damaged (not a readable PNG)"]


@pytest.mark.parametrize("name", ["stations.jsonl", "session.yaml", "result.json", "frames/station-0001.png",
                                  "frames"])
def test_a_link_in_a_session_folder_is_refused_before_anything_is_written(tmp_path, stations, name):
    folder = tmp_path / "s"
    recorded_session(folder, stations)
    with Session.create(folder, metadata(), resume=True) as session:
        session.write_result({"transform": np.eye(4)})
    link = folder / name
    elsewhere = tmp_path / "elsewhere" / link.name
    elsewhere.parent.mkdir()
    os.replace(link, elsewhere)
    link.symlink_to(elsewhere, target_is_directory=elsewhere.is_dir())
    files = [p for p in sorted(tmp_path.rglob("*")) if p.is_file() and not p.is_symlink()]
    before = {p: p.read_bytes() for p in files}
    for opening in (lambda: Session.create(folder, metadata(), resume=True),  # --resume
                    lambda: Session.open(folder), lambda: Session.open(folder, readonly=True)):
        with pytest.raises(BadInputFileError) as info:
            opening().close()
        message = one_line(info)
        assert message.startswith(f"{link} is a symbolic link (to {elsewhere})") and "retry" in message
    assert {p: p.read_bytes() for p in files} == before  # nothing appended, repaired or replaced through it
    assert sorted(p.name for p in folder.iterdir()) == sorted(["frames", "result.json", "session.yaml",
                                                               "stations.jsonl"])  # no lock, no temporaries
    (folder / name).unlink()
    if elsewhere.is_dir():
        os.replace(elsewhere, link)  # the folder itself put back, as the message says
    else:
        link.write_bytes(elsewhere.read_bytes())
    with Session.create(folder, metadata(), resume=True) as session:
        assert session.damage() == ([], [])


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_pose_pairs_solve_to_truth(tmp_path, setup):
    truth = random_stations(8, setup=setup, rng=21)
    folder = tmp_path / "s"
    with Session.create(folder, metadata(n_stations=9, setup=setup)) as session:
        for i in range(8):
            session.append_station(station_record(i if i < 3 else i + 1, gripper2base=truth.gripper2base[i],
                                                  target2cam=truth.target2cam[i]))
        session.append_station(station_record(3, reason="target not found"))
    pairs = Session.open(folder, readonly=True).pose_pairs()
    assert pairs.station_names == ["0", "1", "2", "4", "5", "6", "7", "8"]
    assert pairs.format == "session" and pairs.source == str(folder)
    np.testing.assert_allclose(pairs.gripper2base, truth.gripper2base, atol=1e-15, rtol=0)
    np.testing.assert_allclose(pairs.target2cam, truth.target2cam, atol=1e-15, rtol=0)
    result = calibrate(pairs.gripper2base, pairs.target2cam, setup=setup, station_names=pairs.station_names)
    np.testing.assert_allclose(result.transform, truth.truth, atol=1e-9, rtol=0)
    np.testing.assert_allclose(result.fixed, truth.fixed, atol=1e-9, rtol=0)


def test_detections_for_pixel_refinement(tmp_path, stations):
    folder = tmp_path / "s"
    detections = [fake_detection(10 + i, seed=i) for i in range(3)]
    with Session.create(folder, metadata()) as session:
        for i, d in enumerate(detections):
            session.append_station(ok_record(stations, i, detection=d))
        session.append_station(station_record(3, reason="bad quality: rms 3.1 px", detection=fake_detection()))
    got = Session.open(folder, readonly=True).detections()
    target = load_target(TARGET)
    assert len(got) == 3
    for want, have in zip(detections, got):
        np.testing.assert_array_equal(have.ids, want.ids)
        np.testing.assert_array_equal(have.image_points, want.image_points.astype(float))
        np.testing.assert_array_equal(have.object_points, target.object_points[want.ids])
        assert have.image_size == (1280, 800) and have.markers == 9


def test_nothing_to_solve(tmp_path):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()) as session:
        session.append_station(station_record(0, reason="target not found"))
    with pytest.raises(BadInputFileError, match=r"no station was recorded ok \(1 failed: target not found\)"):
        Session.open(folder, readonly=True).pose_pairs()


# ------------------------------------------------------------------------------ locks


def test_lock_held_by_a_live_process_is_refused(tmp_path):
    folder = tmp_path / "s"
    with Session.create(folder, metadata()):
        with pytest.raises(SessionLockedError, match=rf"PID {os.getpid()} on .* \(this process\)"):
            Session.open(folder)
        Session.open(folder, readonly=True)  # reading needs no lock
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock = {"pid": sleeper.pid, "host": socket.gethostname(), "since_utc": "2025-01-01T00:00:00Z"}
        (folder / ".lock").write_text(json.dumps(lock))
        with pytest.raises(SessionLockedError) as exc:
            Session.open(folder)
        assert f"is being written by hecal PID {sleeper.pid}" in one_line(exc)
        assert json.loads((folder / ".lock").read_text())["pid"] == sleeper.pid  # untouched
        (folder / ".lock").write_text(json.dumps({**lock, "host": "another-machine"}))
        with pytest.raises(SessionLockedError, match="on another-machine: if no hecal is writing it, delete"):
            Session.open(folder)
        (folder / ".lock").write_text("")  # just created by another hecal, not written yet
        with pytest.raises(SessionLockedError, match="being opened by another hecal right now"):
            Session.open(folder)
    finally:
        sleeper.kill()
        sleeper.wait()


def test_stale_lock_is_taken_over_with_a_warning(tmp_path, stations, caplog):
    folder = tmp_path / "s"
    Session.create(folder, metadata()).close()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    (folder / ".lock").write_text(json.dumps({"pid": pid, "host": socket.gethostname()}))
    with caplog.at_level("WARNING", logger="hecal.acquisition.session"), Session.open(folder) as session:
        assert session.warnings == [f"{folder / '.lock'}: hecal PID {pid} on {socket.gethostname()} is no longer "
                                    "running (stale lock): took the session over"]
        assert json.loads((folder / ".lock").read_text())["pid"] == os.getpid()
        session.append_station(ok_record(stations, 0))
    assert "stale lock" in caplog.text
    assert not (folder / ".lock").exists()

    # An empty lock left long ago by a crash between creating and writing it.
    (folder / ".lock").write_text("")
    old = time.time() - 60
    os.utime(folder / ".lock", (old, old))
    with Session.open(folder) as session:
        assert "empty or unreadable" in session.warnings[0]
        assert len(session.records) == 1


def test_leftovers_of_a_crash_do_not_block(tmp_path):
    """A crash mid-create leaves a stale lock and a temporary file; creating again works."""
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / ".lock").write_text(json.dumps({"pid": 2**22 + 12345, "host": socket.gethostname()}))
    (folder / ".tmp-99-session.yaml").write_text("half")
    with Session.create(folder, metadata()) as session:
        assert "no longer running" in session.warnings[0]
        assert not list(folder.rglob(".tmp-*"))
    (folder / "frames" / ".tmp-99-station-0001.png").write_bytes(b"half")
    with Session.open(folder):
        assert not list(folder.rglob(".tmp-*"))
