"""The next view for a hand-moved arm and its words: what a person does with the words lands near
the view, the view is new and keeps the board in the image, and it lowers the bound most."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hecal.fakes.cell import SimulatedCell
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, transform_distance
from hecal.planning.guidance import (
    HAND_CONSTRAINTS,
    CameraMotion,
    apply_motion,
    camera_motion,
    candidate_views,
    instruction,
    next_view,
    parse_instruction,
    predicted_bound,
)
from hecal.planning.optimiser import station_problems
from hecal.planning.views import pattern_corners


@pytest.fixture(scope="module")
def cell():
    return SimulatedCell(setup="eye-in-hand")


def test_a_person_following_the_words_lands_within_their_rounding_of_the_view(cell):
    centre = pattern_corners(cell.target).mean(axis=0)
    start = invert(cell.true_target2cam())
    for view in candidate_views(cell.target, 0.42)[::37]:
        words = instruction(camera_motion(invert(start), view))
        reached = apply_motion(start, parse_instruction(words), centre)
        rotation, translation = transform_distance(reached, view)
        # whole cm per axis, the roll in whole degrees (left out below 3 deg), the aim taken again from
        # the board's centre from where the camera got to
        assert translation <= math.sqrt(3) * 0.005 + 1e-9, words
        assert rotation < math.radians(4.0), words


def test_the_words_say_each_part_of_the_move_in_the_cameras_own_directions():
    motion = CameraMotion(np.array([-0.10, -0.03, 0.05]), math.radians(25), math.radians(90))
    assert instruction(motion) == ("move the camera 10 cm to the left, 3 cm up and 5 cm forward (towards the board), "
                                   "keep the board in the middle of the image (turning the camera about 25 deg), and "
                                   "roll it 90 deg clockwise (seen from behind the camera)")
    assert instruction(CameraMotion(np.zeros(3), 0.0, math.radians(-45))) == \
        "roll it 45 deg anticlockwise (seen from behind the camera)"
    assert instruction(CameraMotion(np.array([0.004, 0.0, 0.0]), math.radians(1), 0.0)).startswith("stay where")
    parsed = parse_instruction(instruction(motion))
    assert np.allclose(parsed.translation_m, motion.translation_m) and parsed.roll_rad == pytest.approx(motion.roll_rad)


def test_the_next_view_is_new_keeps_the_board_in_view_and_lowers_the_bound_most(cell):
    x, y = cell.truth()
    views = [invert(cell.true_target2cam())]
    g = [y @ views[0] @ invert(x)]
    for _ in range(4):
        ranked = next_view(np.stack(g), np.stack(views), x, y, "eye-in-hand", cell.target, cell.intrinsics)
        best = ranked[0]
        assert not station_problems(best.gripper2base[None], best.cam2target[None], cell.target, cell.intrinsics,
                                    HAND_CONSTRAINTS)
        turns = [transform_distance(best.cam2target, v)[0] for v in views]
        assert min(turns) >= math.radians(5)
        # no other candidate gives a lower predicted error of X with the stations taken
        assert all(best.bound_rad ** 2 + best.bound_m ** 2 <= other.bound_rad ** 2 + other.bound_m ** 2 + 1e-12
                   for other in ranked[1:])
        views.append(best.cam2target)
        g.append(best.gripper2base)
    bound = predicted_bound(np.stack(g), np.stack(views), x, y, "eye-in-hand")
    assert bound == pytest.approx((best.bound_rad, best.bound_m), rel=0.05)  # the weak prior no longer matters


def test_a_view_the_arm_refuses_is_passed_over(cell):
    x, y = cell.truth()
    view = invert(cell.true_target2cam())
    g = (y @ view @ invert(x))[None]
    free = next_view(g, view[None], x, y, "eye-in-hand", cell.target, cell.intrinsics)
    asked = []

    def refused(flange):
        asked.append(flange)
        return len(asked) == 1  # the best one is out of reach

    chosen = next_view(g, view[None], x, y, "eye-in-hand", cell.target, cell.intrinsics, refused=refused)
    assert len(asked) == 2 and len(chosen) == 1
    assert np.allclose(chosen[0].cam2target, free[1].cam2target)


def test_a_tilted_move_is_undone_by_its_own_words(cell):
    centre = pattern_corners(cell.target).mean(axis=0)
    start = invert(cell.true_target2cam())
    turned = start @ make_transform(matrix_from_rotvec([0.0, 0.0, math.radians(30)]), [0.0, 0.0, 0.0])
    words = instruction(camera_motion(invert(turned), start))
    assert words == "roll it 30 deg anticlockwise (seen from behind the camera)"
    assert transform_distance(apply_motion(turned, parse_instruction(words), centre), start)[0] < 1e-6
