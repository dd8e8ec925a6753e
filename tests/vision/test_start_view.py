"""The start view (hecal.vision.frames.start_view_problem): a calibration from where the arm stands
starts only from a frame that shows the whole board, large enough and not edge-on; otherwise one
line says what to do. Frames are rendered from known poses, so every verdict is checked against
the geometry that made it."""

import math

import numpy as np
import pytest

from hecal.cell.world import load_world
from hecal.fakes.render import render_view
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec
from hecal.vision.detect import TargetDetector
from hecal.vision.frames import measure_frame, start_view_problem
from hecal.vision.pose import QualityThresholds

WORLD = load_world()
TARGET = WORLD.target
CAMERA = WORLD.intrinsics()
CENTRE = TARGET.object_points.mean(axis=0)


def _view(distance_m: float, tilt_rad: float = 0.0, shift_m=(0.0, 0.0)) -> np.ndarray:
    """``target2cam`` of a camera ``distance_m`` from the pattern centre, tilted about the target's x
    axis by ``tilt_rad``, its line of sight moved by ``shift_m`` (m, in the target plane)."""
    tilt = matrix_from_rotvec([tilt_rad, 0.0, 0.0])
    aim = CENTRE + [shift_m[0], shift_m[1], 0.0]
    cam2target = make_transform(tilt, aim - tilt[:, 2] * distance_m)
    return invert(cam2target)


def _problem(target2cam) -> str | None:
    size = CAMERA.image_size
    frame = render_view(TARGET, target2cam, CAMERA.camera_matrix, CAMERA.dist_coeffs, size, noise_sigma=1.0,
                        rng=np.random.default_rng(0))
    measured = measure_frame("start", frame, TargetDetector(TARGET), CAMERA, QualityThresholds())
    return start_view_problem(measured, TARGET, CAMERA)


def test_a_whole_face_on_board_starts():
    assert _problem(_view(0.4, math.radians(10))) is None


@pytest.mark.parametrize("shift, edge", [((0.22, 0.0), "left"), ((-0.22, 0.0), "right")])
def test_a_cut_board_names_the_edge_and_counts_the_corners(shift, edge):
    # the line of sight moved along +x of the target (= +x of the camera here): the board slides left
    problem = _problem(_view(0.4, 0.0, shift))
    assert problem is not None and problem.startswith("jog the arm until the camera sees the whole board: ")
    seen, total = (int(v) for v in problem.split(": ", 1)[1].split(" inner corners")[0].split(" of "))
    assert 0 < seen < total == TARGET.feature_count
    assert f"the {edge} edge is cut" in problem or f"{edge} and" in problem or f"and {edge}" in problem


def test_the_cut_edge_follows_the_image_not_the_board():
    left = _problem(_view(0.4, 0.0, (-0.22, 0.0)))
    right = _problem(_view(0.4, 0.0, (0.22, 0.0)))
    assert left != right and ("left" in left) != ("left" in right)


def test_a_board_far_away_is_refused_as_too_far():
    problem = _problem(_view(1.3))  # every corner found, but the board covers about 1 % of the image
    assert problem is not None and "too far" in problem and "move the camera closer" in problem
    assert "at 1.30 m" in problem


def test_no_board_at_all_says_jog_and_why():
    problem = _problem(_view(2.5))  # too small to decode
    assert problem.startswith("jog the arm until the camera sees the whole board: the target is not found")


def test_a_board_seen_edge_on_is_refused():
    problem = _problem(_view(0.45, math.radians(64)))
    assert problem is not None and "edge-on (64 deg from face-on" in problem and "turn the camera" in problem
    assert _problem(_view(0.45, math.radians(45))) is None  # within the limit it starts
