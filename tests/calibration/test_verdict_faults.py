"""The final verdict on simulated cells with one fault each: a camera slipping on its bracket, the
lens distortion left out of the intrinsics, a target whose squares are 2 % larger in its spec than
printed (the other classes: tests/fakes/test_fake_faults.py, test_focal.py,
test_consistency_and_scale.py). benchmarks/verification_roc.py measures their rates."""

from __future__ import annotations

import dataclasses

import numpy as np
import yaml

from hecal.fakes import cell as sim
from hecal.jobs.handeye import run_handeye
from hecal.vision.intrinsics import save_intrinsics


def _run(folder, setup: str, seed: int, options: str = "", **files) -> dict:
    sim.reset_cells()
    run = run_handeye(folder / "s", robot=f"sim://?setup={setup}&seed={seed}{options}", setup=setup, stations=12,
                      dry_run=True, seed=seed, **files)
    sim.reset_cells()
    return run.result


def test_squares_larger_in_the_spec_than_printed_are_named_eye_to_hand(tmp_path):
    # eye-to-hand the board rides on the flange; held at one distance from the camera its size error
    # went into X (scale 1.0045 for 1.02): the plan spreads the distances, so the scale shows all of it
    spec = sim.get_cell(None, "eye-to-hand", 1).target.to_dict()
    for key in ("square_size_m", "marker_size_m"):
        if key in spec:
            spec[key] *= 1.02
    (tmp_path / "target.yaml").write_text(yaml.safe_dump(spec))
    result = _run(tmp_path, "eye-to-hand", 1, target=tmp_path / "target.yaml")
    assert result["verdict"]["word"] != "PASS"
    assert result["scale"]["off"] and abs(result["scale"]["scale"] - 1.02) < 0.003, result["scale"]
    line = result["verdict"]["line"]
    assert "squares are 2.0 % larger" in line or "squares are 1.9 % larger" in line, line


def test_the_distortion_left_out_is_not_a_pass(tmp_path):
    camera = sim.get_cell(None, "eye-in-hand", 4).intrinsics
    pinhole = dataclasses.replace(camera, dist_coeffs=np.zeros_like(np.asarray(camera.dist_coeffs, dtype=float)))
    save_intrinsics(tmp_path / "pinhole.yaml", pinhole)
    result = _run(tmp_path, "eye-in-hand", 4, intrinsics=tmp_path / "pinhole.yaml")
    assert result["verdict"]["word"] != "PASS"
    assert "something else varies between stations" in result["verdict"]["line"], result["verdict"]["line"]


def test_a_camera_slipping_on_its_bracket_is_not_a_pass(tmp_path):
    result = _run(tmp_path, "eye-to-hand", 5, "&slip=camera:0.5mrad")
    assert result["verdict"]["word"] != "PASS"
    assert "the board or camera moved" in result["verdict"]["line"], result["verdict"]["line"]
    # another focal length was tried, and does not make the stations agree: not named
    assert result["focal_test"]["explains"] is False and "focal length" not in result["verdict"]["line"]


def test_a_focal_length_one_percent_long_is_named_eye_to_hand_where_the_scale_cannot_see_it(tmp_path):
    from hecal.calibration.focal import with_focal_factor

    save_intrinsics(tmp_path / "long.yaml", with_focal_factor(sim.get_cell(None, "eye-to-hand", 1).intrinsics, 1.01))
    result = _run(tmp_path, "eye-to-hand", 1, intrinsics=tmp_path / "long.yaml")
    assert result["verdict"]["word"] != "PASS" and not result["scale"]["off"]  # the scale reads 1.0000
    focal = result["focal_test"]
    assert focal["explains"] and abs(focal["factor"] - 1 / 1.01) < 0.002, focal
    assert "the focal length is about 1.0 % too long" in result["verdict"]["line"], result["verdict"]["line"]
