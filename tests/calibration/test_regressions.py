"""Regressions found by review of the core: each test is a case that once failed.

OpenCV's methods are wrapped for comparison, not repaired: where one of them returns a wrong
answer without an error, hecal must refuse it with a SolverError rather than pass it on.
"""

from __future__ import annotations

import numpy as np
import pytest

import hecal
from hecal.fakes.synthetic import (
    DEFAULT_CAM2BASE,
    DEFAULT_TARGET2GRIPPER,
    perturb,
    random_stations,
    random_views,
    stations_from_views,
    tsai_lenz_ring,
)
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import invert, make_transform, matrix_from_rotvec, transform_distance

SETUPS = ("eye-in-hand", "eye-to-hand")


def error(result, truth):
    rot, trans = transform_distance(result.transform, truth)
    return float(rot), float(trans)


# 1. andreff on Tsai & Lenz's ring, noise-free. Was: passed on silently: rotation exact, translation 0.166 m
#    (eye-in-hand) / 0.173 m (eye-to-hand)
#    off, verdict "unique", no warning. Cause: on the ring every camera motion is a pure
#    rotation about the target centre (d = 0, all views at one distance), so OpenCV's joint
#    12-unknown linear system (vec(s R_X), t_X) has a one-parameter null space
#    (s R_X, p_A - s R_X p_B); OpenCV rescales R afterwards but keeps the min-norm t.
#    Possible fix: in hecal.calibration.solvers.opencv, re-solve t_X from eq. (15) with the returned R
#    for andreff (or for every OpenCV method), or reject the answer when it does not close
#    the loops.
@pytest.mark.parametrize("setup", SETUPS)
def test_andreff_on_the_ring_is_refused_not_passed_on(setup):
    s = tsai_lenz_ring(8, np.radians(30), setup=setup)
    with pytest.raises(hecal.SolverError, match="andreff.*does not close the station loops"):
        hecal.calibrate(s.gripper2base, s.target2cam, setup=setup, method="andreff")
    # the same stations are fine for hecal's own methods
    rot, trans = error(hecal.calibrate(s.gripper2base, s.target2cam, setup=setup, method="tsai"), s.truth)
    assert rot < 1e-9 and trans < 1e-9


# 2. andreff on the noisy ring (N = 12, TSAI_LENZ_NOISE), eye-in-hand: expected an accurate
#    answer or a HecalError (eye-to-hand now raises SolverError, which is fine). Got for seed
#    0: rotation 0.6 mrad but translation 0.167 m off, verdict "unique" (same cause as 1).
def test_andreff_on_the_noisy_ring_is_accurate_or_refuses():
    setup = "eye-in-hand"
    for seed in range(5):
        s = tsai_lenz_ring(12, np.radians(30), noise=TSAI_LENZ_NOISE, rng=seed, setup=setup)
        try:
            result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup,
                                     method="andreff")
        except hecal.HecalError as exc:  # refused (every seed, measured): for the loop check that fixed it
            assert isinstance(exc, hecal.SolverError) and "does not close the station loops" in str(exc), seed
            continue
        rot, trans = error(result, s.truth)
        assert rot < 1e-2 and trans < 6e-3, seed


# 3. daniilidis, eye-to-hand, noisy random stations. Expected: rotation < 10 mrad and
#    translation < 6 mm (twice the ml band, like the other closed forms). Got for seed 1:
#    rotation 3.03 rad, translation 40.4 m, verdict "unique", no warning; the noise-free set
#    of the same seed is exact. Repro:
#      s = random_stations(12, "eye-to-hand", noise=TSAI_LENZ_NOISE, rng=1)
#      hecal.calibrate(s.gripper2base, s.target2cam, setup="eye-to-hand", method="daniilidis")
#    The other 9 seeds of 0..9 are fine (0.2 - 2.2 mrad). Looks like a quaternion-sign /
#    dual-quaternion branch failure inside OpenCV's Daniilidis; hecal passes it through.
#    Possible fix: check the loop residuals of an OpenCV answer and raise SolverError (or fall
#    back) when they are gross.
def test_daniilidis_eye_to_hand_with_noise_is_accurate_or_refused():
    refused = 0
    for seed in range(10):
        s = random_stations(12, "eye-to-hand", noise=TSAI_LENZ_NOISE, rng=seed)
        try:
            result = hecal.calibrate(s.gripper2base, s.target2cam, setup="eye-to-hand", method="daniilidis")
        except hecal.SolverError:
            refused += 1
            continue
        rot, trans = error(result, s.truth)
        assert rot < 1e-2 and trans < 6e-3, seed
    assert refused <= 2  # seed 1 is the known OpenCV branch failure


# 4. Tsai with a hand-eye rotation of exactly 180 degrees (e.g. a camera mounted with
#    R = diag(1, -1, -1), a very common CAD value). Expected: recovered to 1e-9 (179.9 deg and
#    pi - 1e-6 rad are). Got: rotation error pi, translation error ~0.77 m, verdict "unique".
#    At exactly pi, P'_cg = tan(theta/2) n is infinite, eq. (12) is singular and lstsq returns
#    a finite min-norm P' whose rotation is below REFRAME_ANGLE, so the reframing step that
#    handles the exception never runs. Possible fix: reframe by a rough rotation from another
#    source (e.g. Chen's Wahba step or a first solve with B turned by a fixed 90 deg), or
#    detect the rank deficiency of eq. (12).
@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("axis", [[1.0, 0.0, 0.0], [0.3, -0.5, 0.8]], ids=["x", "generic"])
def test_tsai_hand_eye_rotation_exactly_180_degrees(setup, axis):
    axis = np.asarray(axis) / np.linalg.norm(axis)
    truth = make_transform(matrix_from_rotvec(axis * np.pi), [0.05, -0.1, 0.2])
    s = stations_from_views(random_views(10, rng=3), setup, truth=truth)
    result = hecal.calibrate(s.gripper2base, s.target2cam, setup=setup, method="tsai")
    rot, trans = error(result, truth)
    assert rot < 1e-9 and trans < 1e-9


# 5. The brief's outlier: one gripper2base shifted by 10 mm and rotated by 1 degree in a
#    noisy (TSAI_LENZ_NOISE) N = 12 set. Expected: rejected. Got: missed in about 40 % of
#    cases (17 of 40 over seeds 0..19 x both setups with random directions; with rotation
#    about the gripper z and a 10 mm shift in x-y, 5 of 20). This test stops at the first
#    miss: eye-in-hand seed 10 (station 3), eye-to-hand seed 2 (station 11). Minimal repro:
#      s = random_stations(12, "eye-to-hand", noise=TSAI_LENZ_NOISE, rng=3)
#      g = s.gripper2base.copy()
#      g[5] = g[5] @ make_transform(matrix_from_rotvec([0, 0, np.radians(1)]),
#                                   [0.006, -0.008, 0.0])
#      hecal.analyze(g, s.target2cam, "eye-to-hand").outliers   # -> {} (score 3.9 < 6)
#    Why: theta_A - theta_B only sees the part of the 1 deg error along each pair's axis
#    (median ~ half of it, ~ 3.5 sigma), and |d_A - d_B| is normalised by
#    noise_rot * |t_A| / (2 sin(theta/2)) ~ 2-3 mm, so a 10 mm shift scores ~ 2. Meanwhile the
#    loop residuals of the same calibration single the station out clearly (ml residual of
#    station 5: 7.9 mm and 13.8 mrad vs <= 2.3 mm and <= 4.2 mrad for the others), so a
#    consensus test on loop residuals (e.g. leave-one-out) would catch it. Also:
#    analysis.noise_translation_m is at its 1e-7 floor on every noisy set tried (see 6).
@pytest.mark.parametrize("setup", SETUPS)
def test_ten_mm_one_degree_outlier_is_rejected(setup):
    names = [f"st{i:02d}" for i in range(12)]
    for seed in range(20):
        s = random_stations(12, setup, noise=TSAI_LENZ_NOISE, rng=seed)
        rng = np.random.default_rng(1000 + seed)
        axis = rng.normal(size=3)
        shift = rng.normal(size=3)
        bad = (5 * seed + 1) % 12
        g = s.gripper2base.copy()
        g[bad] = g[bad] @ make_transform(
            matrix_from_rotvec(axis / np.linalg.norm(axis) * np.radians(1.0)),
            shift / np.linalg.norm(shift) * 0.010,
        )
        result = hecal.calibrate(g, s.target2cam, setup=setup, station_names=names)
        assert list(result.stations_rejected) == [bad], seed
        assert names[bad] in result.stations_rejected[bad]
        rot, trans = error(result, s.truth)
        assert rot < 5e-3 and trans < 3e-3, seed
        kept = hecal.calibrate(g, s.target2cam, setup=setup, reject_outliers=False)
        assert bad in kept.stations_used


# 6. False outlier on clean noisy data, eye-to-hand, target 1.2 - 1.9 m from the camera,
#    robot motions rotating about axes near the base origin (turning the base joint).
#    Expected: no outliers. Got: seed 2 -> station 2 flagged (score 7.3; its median
#    |theta_A - theta_B| = 0.051 deg, |d_A - d_B| = 2.14 mm), seed 9 -> station 4, out of
#    40 seeds; other stations score up to 5. Why (hypothesis): _invariant_violation
#    normalises |d_A - d_B| by noise_trans + noise_rot * |t_A| / (2 sin(theta/2)) without the
#    camera-range lever ("reach", ~1.6 m here: camera rotation noise 1.5 mrad * 1.6 m ~ 2.4 mm
#    on d_B) that _invariant_noise includes; and because _invariant_noise subtracts
#    noise_rot * (lever + reach), noise_translation_m collapses to its 1e-7 floor.
def _far_target_eye_to_hand(seed):
    rng = np.random.default_rng(seed)
    m0 = make_transform(matrix_from_rotvec([0.3, 0.2, -0.5]), [0.4, 0.1, 0.5])
    screws = [np.eye(4)]
    for _ in range(9):
        axis = rng.normal(size=3)
        screws.append(make_transform(
            matrix_from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0.3, 1.0)),
            rng.uniform(-0.2, 0.2, size=3)))
    base2gripper = m0 @ np.stack(screws)
    target2cam = invert(DEFAULT_CAM2BASE) @ invert(base2gripper) @ DEFAULT_TARGET2GRIPPER
    rng = np.random.default_rng(seed)  # a fresh stream for the noise
    g = perturb(invert(base2gripper), TSAI_LENZ_NOISE.robot_rotation_rad,
                TSAI_LENZ_NOISE.robot_translation_m, rng)
    c = perturb(target2cam, TSAI_LENZ_NOISE.camera_rotation_rad,
                TSAI_LENZ_NOISE.camera_translation_m, rng)
    return g, c


def test_no_false_outlier_eye_to_hand_far_target():
    flagged = []
    for seed in range(40):
        g, c = _far_target_eye_to_hand(seed)
        analysis = hecal.analyze(g, c, "eye-to-hand")
        if analysis.outliers:
            flagged.append((seed, list(analysis.outliers)))
    assert flagged == []


# 7. Noisy coaxial motions (all rotations about one line along z, TSAI_LENZ_NOISE) get the
#    verdict "translation-free" ("the rotation is determined but the position along z is
#    not"), but a coaxial set does not determine the rotation about the axis either (Chen
#    Sec. 5): expected "undetermined". Noise-free the same set is "undetermined". The noise
#    scatters the axis lines by ~1 mm (axis direction noise ~ 1.5 mrad * sqrt(2) /
#    (2 sin(theta/2)) times the 0.22 m offset of the line from the origin), which passes the
#    fixed MIN_LINE_SEPARATION = 1 mm test because noise_translation_m is at its 1e-7 floor
#    and the rotation noise is not propagated into the line offsets. calibrate() still
#    raises DegenerateMotionError, so only the message (and the free_direction claim) is
#    wrong.
@pytest.mark.parametrize("setup", SETUPS)
def test_noisy_coaxial_set_stays_undetermined(setup):
    m0 = make_transform(matrix_from_rotvec([0.3, 0.2, -0.5]), [0.4, 0.1, 0.5])
    point = np.array([0.1, 0.2, 0.0])
    z = np.array([0.0, 0.0, 1.0])
    screws = []
    for angle, slide in [(0, 0.0), (25, 0.01), (50, -0.02), (-35, 0.0), (70, 0.03)]:
        r = matrix_from_rotvec(z * np.radians(angle))
        screws.append(make_transform(r, point - r @ point + slide * z))
    m = m0 @ np.stack(screws)
    if setup == "eye-in-hand":
        from hecal.fakes.synthetic import DEFAULT_CAM2GRIPPER as x
        from hecal.fakes.synthetic import DEFAULT_TARGET2BASE as y
    else:
        x, y = DEFAULT_CAM2BASE, DEFAULT_TARGET2GRIPPER
    g0 = m if setup == "eye-in-hand" else invert(m)
    c0 = invert(x) @ invert(m) @ y
    assert hecal.analyze(g0, c0, setup).verdict == "undetermined"
    for seed in range(4):
        rng = np.random.default_rng(seed)
        g = perturb(g0, TSAI_LENZ_NOISE.robot_rotation_rad, TSAI_LENZ_NOISE.robot_translation_m,
                    rng)
        c = perturb(c0, TSAI_LENZ_NOISE.camera_rotation_rad,
                    TSAI_LENZ_NOISE.camera_translation_m, rng)
        assert hecal.analyze(g, c, setup).verdict == "undetermined", seed
