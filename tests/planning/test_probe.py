"""Tests of hecal.planning.probe: the bounded probe around a jogged start pose (issue 11).

Each synthetic cell is drawn from a seeded rng:

* eye-in-hand: a 200 x 150 mm board anywhere plausible on the table (0.3-0.7 m out, +-0.4 m
  across, 0-0.2 m up), at any yaw and tilted up to 15 deg; the camera on a bracket up to 80 mm and
  30 deg off a nominal mount (optical axis along the flange's z, at the flange origin), at any roll
  about its optical axis; the start pose looks at the board centre from 0.3-0.6 m, up to 30 deg
  off face-on, at any roll.
* eye-to-hand: a fixed camera 0.9-1.4 m out and 0.4-1.0 m up, looking at the workspace at any
  roll; the board on a bracket up to 80 mm and 30 deg off a nominal mount (centred on the flange
  axis, 20 mm out, facing away from the flange), any roll about its normal; the start pose shows
  it to the camera from 0.5-1.0 m, up to 30 deg off face-on.

Measurements: ``target2cam = inv(X) inv(G) Y`` (eye-in-hand) or ``inv(X) G Y`` (eye-to-hand) for
the commanded flange pose ``G``; then the flange pose and the target pose are perturbed with
:data:`hecal.planning.probe.PROBE_NOISE` (robot 0.1 mm / 0.1 mrad, camera 0.1 mm / 0.5 mrad, RMS
magnitudes; hecal.geometry.noise holds only Tsai & Lenz's 1.5 mrad, which is coarser than a UR
and a PnP pose of a board at 0.3-0.6 m).

Measured on 40 cells per setup (seeds 0-39, ``python benchmarks/probe.py``; the tests take seeds
0-7 and keep a margin over the worst of the 40):

* R_X from the translations: median 0.10 / worst 0.27 deg eye-in-hand, 0.13 / 0.23 deg eye-to-hand;
* the probe's X: median 1.5 mrad, 0.9 mm / worst 3.1 mrad, 2.2 mm eye-in-hand; median 1.1 mrad,
  0.9 mm / worst 2.2 mrad, 1.8 mm eye-to-hand;
* the probe's Y: worst 3.1 mrad, 2.0 mm (target2base) eye-in-hand; 2.2 mrad, 0.9 mm
  (target2gripper) eye-to-hand;
* from a CAD guess (3 deg, 20 mm off) without the translation stage: X worst 6.0 mrad, 2.3 mm
  eye-in-hand, 2.7 mrad, 2.0 mm eye-to-hand;
* the board centre stays within 5.5 deg of where the start saw it (the 30 mm translations at
  0.3 m; the rotation stage alone moves it at most 2.3 deg).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hecal.errors import BadInputError, DegenerateMotionError
from hecal.fakes.synthetic import perturb, random_views
from hecal.geometry.se3 import (
    invert,
    make_transform,
    matrix_from_rotvec,
    rotation_distance,
    transform_distance,
)
from hecal.planning.probe import (
    PROBE_CAP_ROTATION_RAD,
    PROBE_CAP_TRANSLATION_M,
    PROBE_NOISE,
    check_probe_bounds,
    estimate_from_probe,
    rotation_from_translations,
    rotation_probe,
    translation_probe,
)

SETUPS = ("eye-in-hand", "eye-to-hand")
CELLS = 8
BOARD_CENTRE = np.array([0.10, 0.075, 0.0])  # a 200 x 150 mm board, origin at a corner


def _unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


def _random_rotation(rng, max_angle_rad):
    return matrix_from_rotvec(_unit(rng.normal(size=3)) * rng.uniform(0, max_angle_rad))


def _in_ball(rng, radius_m):
    return _unit(rng.normal(size=3)) * radius_m * rng.uniform(0, 1) ** (1 / 3)


def _rz(angle):
    return matrix_from_rotvec([0.0, 0.0, angle])


def _look_at(eye, point, rng):
    """cam2base rotation of a camera at ``eye`` whose optical axis (z) points at ``point``, any roll."""
    z = _unit(np.asarray(point) - eye)
    x = _unit(np.cross(z, rng.normal(size=3)))
    return np.stack([x, np.cross(z, x), z], axis=1)


class Cell:
    """A synthetic cell: true X, Y, a start flange pose, and noisy measurements of any station."""

    def __init__(self, setup, seed):
        rng = np.random.default_rng(seed)
        self.setup, self.rng = setup, rng
        bracket = make_transform(_random_rotation(rng, math.radians(30)), _in_ball(rng, 0.08))
        view = make_transform(np.eye(3), BOARD_CENTRE) @ random_views(
            1, rng, max_tilt_rad=math.radians(30), distance_m=(0.3, 0.6) if setup == "eye-in-hand" else (0.5, 1.0)
        )[0]  # cam2target looking at the board centre
        if setup == "eye-in-hand":
            yaw_tilt = _rz(rng.uniform(-math.pi, math.pi)) @ _random_rotation(rng, math.radians(15))
            board = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4), rng.uniform(0.0, 0.2)])
            # the board faces up: its z (into the board) points down; board centre at ``board``
            self.fixed = make_transform(yaw_tilt @ matrix_from_rotvec([math.pi, 0, 0]), board) @ make_transform(
                np.eye(3), -BOARD_CENTRE)  # target2base
            self.x = bracket @ make_transform(_rz(rng.uniform(-math.pi, math.pi)), [0, 0, 0])  # cam2gripper
            self.start = self.fixed @ view @ invert(self.x)
        else:
            eye = np.array([rng.uniform(0.9, 1.4), rng.uniform(-0.6, 0.6), rng.uniform(0.4, 1.0)])
            aim = np.array([rng.uniform(0.3, 0.5), rng.uniform(-0.2, 0.2), rng.uniform(0.2, 0.4)])
            self.x = make_transform(_look_at(eye, aim, rng), eye)  # cam2base
            nominal = make_transform(matrix_from_rotvec([math.pi, 0, 0]), [0, 0, 0.02])
            roll = make_transform(_rz(rng.uniform(-math.pi, math.pi)), [0, 0, 0])
            self.fixed = bracket @ nominal @ roll @ make_transform(np.eye(3), -BOARD_CENTRE)  # target2gripper
            self.start = self.x @ invert(view) @ invert(self.fixed)

    def target2cam_true(self, gripper2base):
        if self.setup == "eye-in-hand":
            return invert(self.x) @ invert(gripper2base) @ self.fixed
        return invert(self.x) @ gripper2base @ self.fixed

    def measure(self, gripper2base, noise=PROBE_NOISE):
        """Noisy ``(gripper2base, target2cam)`` ``(K, 4, 4)`` at the commanded flange poses."""
        g = np.asarray(gripper2base, float).reshape(-1, 4, 4)
        c = self.target2cam_true(g)
        return (
            perturb(g, noise.robot_rotation_rad, noise.robot_translation_m, self.rng),
            perturb(c, noise.camera_rotation_rad, noise.camera_translation_m, self.rng),
        )

    def run_probe(self, **kwargs):
        """Start, translation stage, R_X, rotation stage: returns everything a test looks at."""
        g0, c0 = self.measure(self.start)
        trans = translation_probe(self.start, self.setup)
        g_t, c_t = self.measure(trans)
        g_t, c_t = np.concatenate([g0, g_t]), np.concatenate([c0, c_t])
        r_x, rms = rotation_from_translations(g_t, c_t, self.setup)
        rot = rotation_probe(self.start, c0[0], r_x, self.setup, target_centre_in_target=BOARD_CENTRE, **kwargs)
        g_r, c_r = self.measure(rot)
        g, c = np.concatenate([g_t, g_r]), np.concatenate([c_t, c_r])
        return dict(trans=trans, rot=rot, r_x=r_x, rms=rms, g=g, c=c, c0=c0[0])


def _cells(setup):
    return [Cell(setup, seed) for seed in range(CELLS)]


@pytest.mark.parametrize("setup", SETUPS)
def test_probe_stations_stay_within_the_bounds(setup):
    for cell in _cells(setup):
        run = cell.run_probe()
        for stations in (run["trans"], run["rot"]):
            rot, trans = transform_distance(stations, cell.start[None])
            assert np.all(rot <= PROBE_CAP_ROTATION_RAD + 1e-12)
            assert np.all(trans <= PROBE_CAP_TRANSLATION_M + 1e-12)
        assert np.allclose(transform_distance(run["trans"], cell.start[None])[0], 0.0, atol=1e-12)
        assert len(run["trans"]) == 6 and len(run["rot"]) == 6


@pytest.mark.parametrize("setup", SETUPS)
def test_lower_bounds_are_honoured(setup):
    for cell in _cells(setup)[:3]:
        run = cell.run_probe(max_rotation_rad=math.radians(6), max_translation_m=0.02)
        rot, trans = transform_distance(run["rot"], cell.start[None])
        assert np.all(rot <= math.radians(6) + 1e-12) and np.all(trans <= 0.02 + 1e-12)
        stations = translation_probe(cell.start, setup, max_translation_m=0.01)
        assert np.all(transform_distance(stations, cell.start[None])[1] <= 0.01 + 1e-12)


@pytest.mark.parametrize("setup", SETUPS)
def test_the_board_stays_in_view(setup):
    """Every probe station sees the board centre within 8 deg of where the start saw it."""
    for cell in _cells(setup):
        run = cell.run_probe()
        stations = np.concatenate([run["trans"], run["rot"]])
        centre = cell.target2cam_true(stations) @ np.append(BOARD_CENTRE, 1.0)
        start = cell.target2cam_true(cell.start) @ np.append(BOARD_CENTRE, 1.0)
        cosine = centre[:, :3] @ _unit(start[:3]) / np.linalg.norm(centre[:, :3], axis=1)
        assert np.degrees(np.max(np.arccos(np.clip(cosine, -1, 1)))) < 8.0
        assert np.all(centre[:, 2] > 0.2)


@pytest.mark.parametrize("setup", SETUPS)
def test_rotation_from_translations_within_a_degree(setup):
    for cell in _cells(setup):
        run = cell.run_probe()
        error = float(rotation_distance(run["r_x"], cell.x[:3, :3]))
        assert error < math.radians(0.5), f"{setup} cell: R_X off by {math.degrees(error):.2f} deg"
        assert run["rms"] < 5e-4


@pytest.mark.parametrize("setup", SETUPS)
def test_probe_estimate_good_enough_to_plan_from(setup):
    for seed, cell in enumerate(_cells(setup)):
        run = cell.run_probe()
        estimate = estimate_from_probe(run["g"], run["c"], setup)
        assert estimate.determined and estimate.verdict == "unique"
        assert estimate.stations == len(run["g"]) == 13
        assert estimate.frames == ("cam2gripper" if setup == "eye-in-hand" else "cam2base")
        x_rot, x_trans = transform_distance(estimate.hand_eye, cell.x)
        y_rot, y_trans = transform_distance(estimate.fixed, cell.fixed)
        where = f"{setup} cell {seed}: X {x_rot * 1e3:.2f} mrad {x_trans * 1e3:.2f} mm, " \
                f"Y {y_rot * 1e3:.2f} mrad {y_trans * 1e3:.2f} mm"
        assert x_rot < 5e-3 and y_rot < 5e-3, where
        assert x_trans < 4e-3 and y_trans < 4e-3, where
        assert estimate.residual_rotation_rad.shape == (estimate.stations,)
        assert np.median(estimate.residual_translation_m) < 1e-3
        assert estimate.translation_rotation is not None


@pytest.mark.parametrize("setup", SETUPS)
def test_probe_estimate_with_tsai(setup):
    for seed, cell in enumerate(_cells(setup)[:4]):
        run = cell.run_probe()
        estimate = estimate_from_probe(run["g"], run["c"], setup, method="tsai")
        x_rot, x_trans = transform_distance(estimate.hand_eye, cell.x)
        assert estimate.method == "tsai" and estimate.covariance is None and estimate.determined
        assert x_rot < 8e-3 and x_trans < 6e-3, f"{setup} cell {seed}: {x_rot * 1e3:.2f} mrad {x_trans * 1e3:.2f} mm"


@pytest.mark.parametrize("setup", SETUPS)
def test_a_cad_guess_skips_the_translation_stage(setup):
    for seed, cell in enumerate(_cells(setup)[:4]):
        guess = cell.x @ make_transform(_random_rotation(cell.rng, math.radians(3)), _in_ball(cell.rng, 0.02))
        g0, c0 = cell.measure(cell.start)
        rot = rotation_probe(cell.start, c0[0], guess[:3, :3], setup, target_centre_in_target=BOARD_CENTRE)
        g_r, c_r = cell.measure(rot)
        estimate = estimate_from_probe(np.concatenate([g0, g_r]), np.concatenate([c0, c_r]), setup, guess=guess)
        x_rot, x_trans = transform_distance(estimate.hand_eye, cell.x)
        assert estimate.determined and estimate.stations == 7
        assert estimate.translation_rotation is None
        assert x_rot < 9e-3 and x_trans < 4e-3, f"{setup} cell {seed}: {x_rot * 1e3:.2f} mrad {x_trans * 1e3:.2f} mm"


@pytest.mark.parametrize("setup", SETUPS)
def test_parallel_translations_are_refused(setup):
    cell = Cell(setup, 100)
    stations = translation_probe(cell.start, setup, directions=[[1, 0, 0], [1, 0.02, 0]])
    g, c = cell.measure(np.concatenate([cell.start[None], stations]))
    with pytest.raises(DegenerateMotionError, match="parallel.*add translations along a direction perpendicular"):
        rotation_from_translations(g, c, setup)
    rot = rotation_probe(cell.start, c[0], cell.x[:3, :3], setup, target_centre_in_target=BOARD_CENTRE)
    g_r, c_r = cell.measure(rot)
    with pytest.raises(DegenerateMotionError, match="parallel"):
        estimate_from_probe(np.concatenate([g, g_r]), np.concatenate([c, c_r]), setup)


@pytest.mark.parametrize("setup", SETUPS)
def test_tiny_translations_are_refused(setup):
    cell = Cell(setup, 101)
    stations = translation_probe(cell.start, setup, max_translation_m=2e-4)
    g, c = cell.measure(np.concatenate([cell.start[None], stations]))
    with pytest.raises(DegenerateMotionError, match="too small against the noise.*translate farther"):
        rotation_from_translations(g, c, setup)


@pytest.mark.parametrize("setup", SETUPS)
def test_rotations_about_one_axis_are_refused(setup):
    cell = Cell(setup, 102)
    run = cell.run_probe()
    rolls = run["rot"][:2]  # the +- turns about the line of sight only
    g, c = cell.measure(np.concatenate([cell.start[None], run["trans"], rolls]))
    with pytest.raises(DegenerateMotionError, match="add (a station|stations) rotated about") as info:
        estimate_from_probe(g, c, setup)
    assert info.value.analysis is not None and not info.value.analysis.determined
    g, c = cell.measure(np.concatenate([cell.start[None], rolls]))  # no translation stage either
    with pytest.raises(DegenerateMotionError, match="add stations rotated about"):
        estimate_from_probe(g, c, setup)


def test_translations_only_are_refused():
    cell = Cell("eye-in-hand", 103)
    g, c = cell.measure(np.concatenate([cell.start[None], translation_probe(cell.start, "eye-in-hand")]))
    with pytest.raises(DegenerateMotionError, match="pure translations only.*add the rotation stage"):
        estimate_from_probe(g, c, "eye-in-hand")


def test_rotated_stations_are_not_translations():
    cell = Cell("eye-in-hand", 104)
    run = cell.run_probe()
    with pytest.raises(BadInputError, match="turned .* deg from station 0's.*pure translations"):
        rotation_from_translations(run["g"], run["c"], "eye-in-hand")


def test_target_travel_in_wrong_units_is_refused():
    cell = Cell("eye-in-hand", 105)
    g, c = cell.measure(np.concatenate([cell.start[None], translation_probe(cell.start, "eye-in-hand")]))
    c[:, :3, 3] *= 1.5  # a board spec with the wrong square size
    with pytest.raises(BadInputError, match="square size"):
        rotation_from_translations(g, c, "eye-in-hand")


def test_bounds_refuse_an_out_of_bound_station():
    cell = Cell("eye-in-hand", 106)
    start = cell.start
    inside = translation_probe(start, "eye-in-hand")
    assert check_probe_bounds(start, inside, PROBE_CAP_ROTATION_RAD, PROBE_CAP_TRANSLATION_M).shape == inside.shape
    far = inside.copy()
    far[3, :3, 3] = start[:3, 3] + [0.0, 0.031, 0.0]
    with pytest.raises(BadInputError, match=r"probe station 3 moves the flange 31\.0 mm"):
        check_probe_bounds(start, far, PROBE_CAP_ROTATION_RAD, PROBE_CAP_TRANSLATION_M)
    turned = inside.copy()
    turned[1, :3, :3] = start[:3, :3] @ matrix_from_rotvec([0.0, math.radians(10.5), 0.0])
    with pytest.raises(BadInputError, match=r"probe station 1 .* 10\.50 deg from the start"):
        check_probe_bounds(start, turned, PROBE_CAP_ROTATION_RAD, PROBE_CAP_TRANSLATION_M)
    # a lowered bound refuses what the default accepts
    with pytest.raises(BadInputError, match="beyond the bounds of 10.0 mm"):
        check_probe_bounds(start, inside, PROBE_CAP_ROTATION_RAD, 0.010)


@pytest.mark.parametrize(
    "rotation, translation, message",
    [
        (math.radians(12), 0.02, "exceeds the cap of 10 deg: give at most 10 deg"),
        (math.radians(5), 0.05, "exceeds the cap of 30 mm: give at most 30 mm"),
        (0.0, 0.02, "positive, finite"),
        (math.radians(5), float("nan"), "positive, finite"),
        (math.radians(5), -0.01, "positive, finite"),
        ("ten", 0.01, "not a number"),
    ],
)
def test_bounds_are_validated(rotation, translation, message):
    cell = Cell("eye-to-hand", 107)
    with pytest.raises(BadInputError, match=message):
        check_probe_bounds(cell.start, cell.start[None], rotation, translation)
    if not isinstance(rotation, str):
        with pytest.raises(BadInputError, match=message):
            rotation_probe(cell.start, cell.target2cam_true(cell.start), cell.x[:3, :3], "eye-to-hand",
                           max_rotation_rad=rotation, max_translation_m=translation)


def test_bounds_too_tight_for_a_rotation_probe():
    cell = Cell("eye-in-hand", 108)
    with pytest.raises(BadInputError, match="at least two need 1 deg; raise the bounds"):
        rotation_probe(cell.start, cell.target2cam_true(cell.start), cell.x[:3, :3], "eye-in-hand",
                       max_rotation_rad=math.radians(5), max_translation_m=0.002)
