"""The probe: a short, bounded set of motions around the start pose that gives a first hand-eye
estimate and locates the target, with nothing about the cell measured by hand (issue 11).

The user has jogged the arm so that the camera sees the whole board (eye-in-hand), or so that the
fixed camera sees the board on the flange (eye-to-hand). From there:

1. :func:`translation_probe`: pure translations of the flange, a few centimetres along three
   non-parallel directions, both signs. A pure translation has ``R_A = I``, so ``A X = X B`` reduces
   to ``t_A = R_X t_B`` (the rotation part of Tsai & Lenz's eq. 15 with ``R_gij = I``, Chen's eq. 12
   with ``R_A = I``): the translations fix the camera's rotation ``R_X`` and nothing else.
   :func:`rotation_from_translations` solves that by orthogonal Procrustes.
2. :func:`rotation_probe`: small rotations about the target's centre, located from the start
   detection and ``R_X``, about three axes (two non-parallel ones suffice: Chen 1991, Sec. 5.1).
3. :func:`estimate_from_probe`: X and Y from every probe station through :func:`hecal.calibrate`,
   with Chen's verdict and the per-station residuals.

Every station a builder returns passes :func:`check_probe_bounds` first: no flange pose more than
the bounds (rotation angle, translation of the flange origin) from the start ever leaves this
module, and the bounds themselves are capped (10 deg, 30 mm).

Frames (docs/conventions.md): eye-in-hand X = ``cam2gripper``, Y = ``target2base``, robot motions
``A`` in the gripper frame; eye-to-hand X = ``cam2base``, Y = ``target2gripper``, ``A`` in the base
frame. Stations are ``gripper2base`` flange poses ``(K, 4, 4)``; metres and radians throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from hecal.calibration.analysis import analyze
from hecal.calibration.pipeline import calibrate, loop_outliers
from hecal.errors import BadInputError, DegenerateMotionError
from hecal.geometry.motions import EYE_IN_HAND, FRAMES, check_setup
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import (
    check_rotation,
    check_transform,
    check_transforms,
    make_transform,
    matrix_from_rotvec,
    rotation_angle,
    transform_distance,
)

#: The largest bounds a probe may be given: rotation of the flange (rad) and translation of the
#: flange origin (m) away from the start pose. A user may lower them, never raise them.
PROBE_CAP_ROTATION_RAD = math.radians(10.0)
PROBE_CAP_TRANSLATION_M = 0.030
#: The builders aim this far inside the bounds, so that rounding never puts a station outside.
BOUND_MARGIN = 0.98
#: The noise the probe's checks assume when none is given: a UR-class arm's repeatability
#: (0.1 mm, 0.1 mrad) and a PnP pose of a board at 0.3-0.6 m (0.1 mm, 0.5 mrad). RMS magnitudes
#: of the 3-D error vectors, as in :class:`hecal.geometry.noise.NoiseModel`.
PROBE_NOISE = NoiseModel(
    robot_rotation_rad=1e-4, robot_translation_m=1e-4, camera_rotation_rad=5e-4, camera_translation_m=1e-4
)
#: Stations whose flange rotation differs from the start's by less than this (rad) are pure
#: translations (the arm's repeatability is ~0.1 mrad; the rotation stage turns by >= 1 deg).
PURE_TRANSLATION_TOLERANCE_RAD = 2e-3
#: Translations that spread less than this (rad) off one line count as parallel.
MIN_TRANSLATION_SPREAD_RAD = math.radians(10.0)
#: Largest predicted standard deviation (rad) of R_X from the translations; above it they are
#: too small against the noise (3 sigma of 5 mrad is 0.9 deg).
MAX_TRANSLATION_ROTATION_STD_RAD = 5e-3
#: Largest relative difference between the target's travel in the camera and the flange's.
MAX_TRANSLATION_SCALE_ERROR = 0.10
#: Largest turn (rad) of the target in the camera between pure flange translations.
MAX_CAMERA_TURN_RAD = math.radians(1.0)
#: A probe rotation smaller than this (rad) is not worth making (Chen's analysis counts motions
#: under 0.5 deg as translations, hecal.calibration.analysis.MIN_SCREW_ANGLE).
MIN_PROBE_ROTATION_RAD = math.radians(1.0)
#: The solved X differing from a given guess by more than this is worth a warning (rad, m).
GUESS_WARNING_RAD = math.radians(10.0)
GUESS_WARNING_M = 0.05


@dataclass
class ProbeEstimate:
    """The first hand-eye estimate of :func:`estimate_from_probe`.

    Attributes:
        hand_eye: ``(4, 4)`` X: ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand), m.
        fixed: ``(4, 4)`` Y, the far side of the loop: ``target2base`` (eye-in-hand) or
            ``target2gripper`` (eye-to-hand), m. Eye-in-hand, ``fixed`` locates the target.
        verdict: Chen's verdict on the probe's motions (:func:`hecal.calibration.analysis.analyze`):
            ``unique`` whenever an estimate is returned (a degenerate probe is refused).
        determined: ``verdict == "unique"``.
        residual_rotation_rad, residual_translation_m: ``(stations,)`` per used station, the
            difference between the measured ``target2cam`` and the one X and Y predict (rad, m).
        stations: how many stations the estimate was solved on.
        setup: ``eye-in-hand`` or ``eye-to-hand``; ``frames``, ``fixed_frames``: the names of X, Y.
        method: the solver :func:`hecal.calibrate` ran (``ml`` or a closed form).
        translation_rotation: ``(3, 3)`` R_X from the translation stage alone
            (:func:`rotation_from_translations`), or None without one.
        translation_rms_m: that fit's RMS residual (m), or None.
        stations_used: indices of the stations solved on; ``stations_rejected``: index -> reason.
        covariance: ``(6, 6)`` covariance of X (rotation rad^2, translation m^2), ``ml`` only.
        warnings: lines worth telling the user.
    """

    hand_eye: np.ndarray
    fixed: np.ndarray
    verdict: str
    determined: bool
    residual_rotation_rad: np.ndarray
    residual_translation_m: np.ndarray
    stations: int
    setup: str = EYE_IN_HAND
    frames: str = "cam2gripper"
    fixed_frames: str = "target2base"
    method: str = "ml"
    translation_rotation: np.ndarray | None = None
    translation_rms_m: float | None = None
    stations_used: list = field(default_factory=list)
    stations_rejected: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None
    warnings: list = field(default_factory=list)


# ============================================================================================ bounds
def check_bounds(
    max_rotation_rad: float,
    max_translation_m: float,
    *,
    cap_rotation_rad: float = PROBE_CAP_ROTATION_RAD,
    cap_translation_m: float = PROBE_CAP_TRANSLATION_M,
) -> tuple[float, float]:
    """Validate a probe's bounds: finite, positive, at most the caps. Returns them as floats."""
    out = []
    for name, value, cap, unit, scale in (
        ("rotation", max_rotation_rad, cap_rotation_rad, "deg", 180.0 / math.pi),
        ("translation", max_translation_m, cap_translation_m, "mm", 1e3),
    ):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise BadInputError(f"the probe's {name} bound {value!r} is not a number") from None
        if not math.isfinite(value) or value <= 0:
            raise BadInputError(
                f"the probe's {name} bound must be a positive, finite number, not {value * scale:g} {unit}: "
                f"give a value up to {cap * scale:g} {unit}"
            )
        if value > cap * (1 + 1e-12):
            raise BadInputError(
                f"the probe's {name} bound {value * scale:g} {unit} exceeds the cap of {cap * scale:g} {unit}: "
                f"give at most {cap * scale:g} {unit} (the probe moves around a jogged pose in an unmeasured cell)"
            )
        out.append(value)
    return out[0], out[1]


def check_probe_bounds(
    start,
    stations,
    max_rotation_rad: float,
    max_translation_m: float,
    *,
    cap_rotation_rad: float = PROBE_CAP_ROTATION_RAD,
    cap_translation_m: float = PROBE_CAP_TRANSLATION_M,
) -> np.ndarray:
    """Refuse any probe station that moves the flange more than the bounds from the start.

    Args:
        start: ``(4, 4)`` the start ``gripper2base``.
        stations: ``(K, 4, 4)`` probe ``gripper2base`` poses.
        max_rotation_rad: largest rotation angle of ``inv(start) @ station``'s rotation (rad).
        max_translation_m: largest distance of the station's flange origin from the start's (m).
        cap_rotation_rad, cap_translation_m: the largest bounds accepted (default 10 deg, 30 mm).

    Returns the validated stations ``(K, 4, 4)``.

    Raises:
        BadInputError: a bound that is not positive and finite or exceeds its cap; a malformed
            pose; a station outside the bounds (naming it and by how much).
    """
    max_rotation_rad, max_translation_m = check_bounds(
        max_rotation_rad, max_translation_m, cap_rotation_rad=cap_rotation_rad, cap_translation_m=cap_translation_m
    )
    start = check_transform(start, "start gripper2base")
    stations = check_transforms(stations, "probe gripper2base")
    rotation, translation = transform_distance(stations, start[None])
    # a station exactly at a bound passes; float rounding of the builders' poses stays inside
    rot_out = rotation > max_rotation_rad * (1 + 1e-9) + 1e-12
    trans_out = translation > max_translation_m * (1 + 1e-9) + 1e-12
    bad = np.flatnonzero(rot_out | trans_out)
    if len(bad):
        k = int(bad[0])
        raise BadInputError(
            f"probe station {k} moves the flange {translation[k] * 1e3:.1f} mm and "
            f"{math.degrees(rotation[k]):.2f} deg from the start, beyond the bounds of "
            f"{max_translation_m * 1e3:.1f} mm and {math.degrees(max_rotation_rad):.2f} deg "
            f"({len(bad)} station(s) outside): nothing was sent to the arm; build the probe with "
            "translation_probe / rotation_probe, or raise the bounds (up to the caps)"
        )
    return stations


# ======================================================================================= translations
def translation_probe(
    start_gripper2base, setup: str, max_translation_m: float = PROBE_CAP_TRANSLATION_M, directions=None
) -> np.ndarray:
    """Flange poses ``(K, 4, 4)`` (``gripper2base``) that translate the flange from the start.

    Every station keeps the start's rotation and moves the flange origin by ``+-max_translation_m``
    (times :data:`BOUND_MARGIN`) along each of ``directions`` (``(D, 3)``, base frame, default the
    base x, y and z axes: ``K = 2 D = 6``), in the order ``+d1, -d1, +d2, -d2, ...``. The start itself
    is not in the list: it is the station whose detection started the probe, and
    :func:`estimate_from_probe` expects it first.

    Eye-in-hand the camera moves with the flange, eye-to-hand the target does: either way the
    motions are pure translations (``R_A = I``) and fix R_X (:func:`rotation_from_translations`).
    A 30 mm move at 0.3 m shifts the view by under 6 deg.
    """
    check_setup(setup)
    _, max_translation_m = check_bounds(PROBE_CAP_ROTATION_RAD, max_translation_m)
    start = check_transform(start_gripper2base, "start gripper2base")
    dirs = np.eye(3) if directions is None else np.asarray(directions, dtype=float).reshape(-1, 3)
    norms = np.linalg.norm(dirs, axis=1)
    if not np.all(np.isfinite(dirs)) or np.any(norms < 1e-9):
        raise BadInputError("probe translation directions must be finite, non-zero 3-vectors (base frame)")
    dirs = dirs / norms[:, None]
    steps = BOUND_MARGIN * max_translation_m * np.repeat(dirs, 2, axis=0) * np.tile([1.0, -1.0], len(dirs))[:, None]
    stations = np.repeat(start[None], len(steps), axis=0)
    stations[:, :3, 3] += steps
    return check_probe_bounds(start, stations, PROBE_CAP_ROTATION_RAD, max_translation_m)


def rotation_from_translations(
    gripper2base, target2cam, setup: str, sigma: NoiseModel | None = None
) -> tuple[np.ndarray, float]:
    """The camera's rotation R_X ``(3, 3)`` from pure translations of the flange, and the fit's RMS (m).

    For a pure translation ``R_A = I``, so ``A X = X B`` leaves ``t_A = R_X t_B`` (Tsai & Lenz's
    eq. 15 with ``R_gij = I``; Chen's eq. 12 with ``R_A = I``): the flange's travel, seen in the
    camera as the target's travel, turned into the robot-side frame. With the flange positions
    ``a_i`` (gripper frame of the start, eye-in-hand; base frame, eye-to-hand) and the target
    positions ``b_i`` (camera frame; negated eye-in-hand, where the target moves against the
    camera), ``R_X`` minimises ``sum |(a_i - mean a) - R_X (b_i - mean b)|^2``: orthogonal
    Procrustes, scipy's ``Rotation.align_vectors``. Summed over all pairs ``(i, j)`` this is the
    same least squares. ``t_B`` is taken as ``t_Cj - t_Ci`` (exact for ``R_B = I``) rather than from
    ``B_ij``, whose ``R_B t_Ci`` would add the camera's rotation noise times the range (0.5 mrad at
    0.4 m is 0.2 mm, twice its translation noise).

    Args:
        gripper2base: ``(N, 4, 4)`` flange poses, all with one rotation (station 0 the start).
        target2cam: ``(N, 4, 4)`` the target poses measured there.
        setup: ``eye-in-hand`` (R_X of ``cam2gripper``) or ``eye-to-hand`` (of ``cam2base``).
        sigma: the noise the "too small" test assumes (default :data:`PROBE_NOISE`).

    Returns:
        ``(rotation, rms_m)``: R_X and the RMS over stations of the residual ``|a_i - R_X b_i|``
        (centred), m.

    Raises:
        BadInputError: fewer than 3 stations, stations that are not pure translations, a target
            that turns in the camera, target travel that does not match the flange's (units,
            intrinsics).
        DegenerateMotionError: the translations are (nearly) parallel, or too small against the noise.
    """
    check_setup(setup)
    sigma = PROBE_NOISE if sigma is None else NoiseModel.from_any(sigma)
    g = check_transforms(gripper2base, "gripper2base")
    c = check_transforms(target2cam, "target2cam")
    if len(g) != len(c):
        raise BadInputError(f"{len(g)} flange poses but {len(c)} target poses: every station needs both")
    if len(g) < 3:
        raise BadInputError(
            f"{len(g)} station(s): R_X from translations needs the start and at least two translations "
            "along non-parallel directions (translation_probe gives six)"
        )
    turned = rotation_angle(np.swapaxes(g[:1, :3, :3], 1, 2) @ g[:, :3, :3])
    if np.max(turned) > PURE_TRANSLATION_TOLERANCE_RAD:
        k = int(np.argmax(turned))
        raise BadInputError(
            f"station {k}'s flange is turned {math.degrees(turned[k]):.2f} deg from station 0's: R_X from "
            "translations needs pure translations (one flange rotation); use translation_probe's stations"
        )
    camera_turn = rotation_angle(c[:1, :3, :3] @ np.swapaxes(c[:, :3, :3], 1, 2))
    if np.max(camera_turn) > MAX_CAMERA_TURN_RAD:
        k = int(np.argmax(camera_turn))
        raise BadInputError(
            f"the target turned {math.degrees(camera_turn[k]):.2f} deg in the camera at station {k} although "
            "the flange only translated: a flipped pose (PnP ambiguity), a loose camera or target, or a "
            "wrong station; re-record that station"
        )
    if setup == EYE_IN_HAND:
        # A_ij = inv(G_j) G_i: t_A = R_G^T (t_Gi - t_Gj) in the gripper frame; t_B = t_Cj - t_Ci
        a = (g[:, :3, 3] - g[0, :3, 3]) @ g[0, :3, :3]
        b = -c[:, :3, 3]
    else:
        # A_ij = G_j inv(G_i): t_A = t_Gj - t_Gi in the base frame; t_B = t_Cj - t_Ci
        a = g[:, :3, 3]
        b = c[:, :3, 3]
    a_c = a - a.mean(axis=0)
    b_c = b - b.mean(axis=0)
    _check_translation_spread(a_c, setup, sigma)
    scale = np.sum(np.linalg.norm(b_c, axis=1)) / np.sum(np.linalg.norm(a_c, axis=1))
    if abs(scale - 1.0) > MAX_TRANSLATION_SCALE_ERROR:
        raise BadInputError(
            f"the target travels {scale:.3g} times as far in the camera as the flange does: check the "
            "target's square size and units, and the camera intrinsics (focal length)"
        )
    rotation, _ = Rotation.align_vectors(a_c, b_c)
    r_x = rotation.as_matrix()
    residual = a_c - b_c @ r_x.T
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return r_x, rms


def _check_translation_spread(a_c: np.ndarray, setup: str, sigma: NoiseModel) -> None:
    """Refuse translations that are (nearly) parallel, or too small to fix R_X against the noise.

    The Procrustes information about a rotation by ``omega`` is ``tr(S) I - S`` with the scatter
    ``S = sum a_c a_c^T``; its smallest eigenvalue is ``s2^2 + s3^2`` (``s1 >= s2 >= s3`` the
    singular values of the centred positions), the rotation about the main direction of travel.
    """
    frame = FRAMES[setup][2]
    _, s, vt = np.linalg.svd(a_c, full_matrices=False)
    side = math.hypot(s[1], s[2]) if len(s) > 2 else (s[1] if len(s) > 1 else 0.0)
    if s[0] <= 0:
        raise DegenerateMotionError(
            "the probe stations do not translate the flange: translate it along at least two "
            "non-parallel directions (translation_probe)"
        )
    spread = math.atan2(side, s[0])
    if spread < MIN_TRANSLATION_SPREAD_RAD:
        d = vt[0]
        raise DegenerateMotionError(
            f"the probe translations are (nearly) parallel: they spread only {math.degrees(spread):.1f} deg off "
            f"the line along ({d[0]:.2f}, {d[1]:.2f}, {d[2]:.2f}) in the {frame} frame, which leaves the "
            "rotation about it free: add translations along a direction perpendicular to it "
            "(translation_probe moves along three)"
        )
    sigma_axis = math.sqrt((sigma.robot_translation_m**2 + sigma.camera_translation_m**2) / 3.0)
    std = sigma_axis / max(side, 1e-300)
    if std > MAX_TRANSLATION_ROTATION_STD_RAD:
        raise DegenerateMotionError(
            f"the probe translations are too small against the noise: R_X would be uncertain by about "
            f"{math.degrees(std):.2f} deg (limit {math.degrees(MAX_TRANSLATION_ROTATION_STD_RAD):.2f} deg): "
            "translate farther (up to the bound) and along more than one direction, or add stations"
        )


# ========================================================================================== rotations
def rotation_probe(
    start_gripper2base,
    start_target2cam,
    rotation_x,
    setup: str,
    max_rotation_rad: float = PROBE_CAP_ROTATION_RAD,
    max_translation_m: float = PROBE_CAP_TRANSLATION_M,
    target_centre_in_target=None,
) -> np.ndarray:
    """Flange poses ``(K, 4, 4)`` (``gripper2base``, ``K = 6``) that turn the camera (eye-in-hand) or
    the target (eye-to-hand) about the target's centre, each within the bounds from the start.

    Three axes through the pivot, each turned ``+-theta``: the line of sight from the camera to
    the target centre, and two axes perpendicular to it (the first along the camera's x axis
    projected off the line of sight), in the order ``+u, -u, +v, -v, +w, -w``; an axis the bounds
    leave less than :data:`MIN_PROBE_ROTATION_RAD` is dropped (``K = 4``). Chen (1991, Sec. 5.1):
    two motions about non-parallel axes determine X uniquely; the third axis and both signs
    balance the estimate. Every station is the
    start turned about the pivot ``P`` by ``R`` in the base frame: ``[R, P - R P] @ start``.
    Each axis turns by ``min(max_rotation_rad, 2 asin(max_translation_m / (2 r)))`` (times
    :data:`BOUND_MARGIN`), ``r`` the flange origin's distance from the axis line, so the flange
    origin moves at most ``max_translation_m``.

    Eye-in-hand the pivot is the target centre ``P = t_G0 + R_G0 (R_X p_c + t_X)`` with ``p_c`` the
    centre in the start's camera frame and the unknown ``t_X`` taken as 0. The flange lies on the
    line of sight then, so the turn about it moves the flange by nothing and gets the full rotation
    bound; the tilts move it by ``2 sin(theta/2) |p_c|``: at 30 mm, 5.7 deg at 0.3 m and 2.9 deg at
    0.6 m. Eye-to-hand the pivot is the flange origin, where the target's centre sits for a board
    centred on the flange, and the flange only turns; only the axis directions need R_X (the line
    of sight in the base frame).

    How far the guessed pivot moves the view: with the true centre ``e`` from the pivot
    (eye-in-hand ``|e| = |t_X|``; eye-to-hand the target centre's distance from the flange origin),
    a turn by ``theta`` moves the target centre, relative to the camera, by ``2 sin(theta/2) |e|``:
    at most 17 mm for ``theta = 10 deg`` and ``|e| = 0.1 m`` (3.3 deg of view at 0.3 m; an
    eye-in-hand tilt of 5.7 deg moves it 10 mm), beside the intended turn of the board by ``theta``.

    Args:
        start_gripper2base: ``(4, 4)`` the start flange pose.
        start_target2cam: ``(4, 4)`` the target pose detected at the start.
        rotation_x: ``(3, 3)`` R_X (:func:`rotation_from_translations`, or a CAD guess's rotation).
        setup: ``eye-in-hand`` or ``eye-to-hand``.
        max_rotation_rad, max_translation_m: the bounds (at most 10 deg and 30 mm).
        target_centre_in_target: ``(3,)`` the board's centre in the target frame (m), e.g. the mean of
            :func:`hecal.planning.views.pattern_corners`; default the target origin.

    Raises:
        BadInputError: bad poses or bounds; bounds so tight that fewer than two axes can turn by
            :data:`MIN_PROBE_ROTATION_RAD`.
    """
    check_setup(setup)
    max_rotation_rad, max_translation_m = check_bounds(max_rotation_rad, max_translation_m)
    start = check_transform(start_gripper2base, "start gripper2base")
    c0 = check_transform(start_target2cam, "start target2cam")
    r_x = check_rotation(rotation_x, "rotation_x")
    centre = np.zeros(3) if target_centre_in_target is None else np.asarray(target_centre_in_target, float)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise BadInputError("target_centre_in_target must be 3 finite numbers (m, target frame)")
    p_c = c0[:3, :3] @ centre + c0[:3, 3]  # target centre in the start's camera frame
    distance = float(np.linalg.norm(p_c))
    if distance < 1e-3:
        raise BadInputError("the start detection puts the target centre at the camera: check start_target2cam")
    if setup == EYE_IN_HAND:
        cam_rotation = start[:3, :3] @ r_x  # cam2base rotation at the start
        pivot = start[:3, 3] + cam_rotation @ p_c  # t_X taken as 0
    else:
        cam_rotation = r_x
        pivot = start[:3, 3].copy()
    sight = cam_rotation @ p_c / distance
    across = cam_rotation[:, 0] - (cam_rotation[:, 0] @ sight) * sight
    if np.linalg.norm(across) < 0.1:  # camera x nearly along the line of sight (an extreme view)
        across = cam_rotation[:, 1] - (cam_rotation[:, 1] @ sight) * sight
    across /= np.linalg.norm(across)
    axes = np.stack([sight, across, np.cross(sight, across)])
    lever = start[:3, 3] - pivot
    radius = np.linalg.norm(lever - (axes @ lever)[:, None] * axes, axis=1)
    by_translation = 2.0 * np.arcsin(np.clip(max_translation_m / np.maximum(2.0 * radius, 1e-12), 0.0, 1.0))
    angles = BOUND_MARGIN * np.minimum(max_rotation_rad, by_translation)
    usable = angles >= MIN_PROBE_ROTATION_RAD
    if np.count_nonzero(usable) < 2:
        raise BadInputError(
            f"the bounds ({max_translation_m * 1e3:.1f} mm, {math.degrees(max_rotation_rad):.2f} deg) let the "
            f"probe turn by only {', '.join(f'{math.degrees(a):.2f}' for a in angles)} deg about its three axes "
            f"(the flange is {radius.max():.2f} m from the pivot): at least two need "
            f"{math.degrees(MIN_PROBE_ROTATION_RAD):.0f} deg; raise the bounds or start closer to the target"
        )
    rotvecs = angles[usable, None] * axes[usable]
    rotvecs = np.repeat(rotvecs, 2, axis=0) * np.tile([1.0, -1.0], len(rotvecs))[:, None]
    turn = matrix_from_rotvec(rotvecs)
    about_pivot = make_transform(turn, pivot - turn @ pivot)
    stations = about_pivot @ start
    return check_probe_bounds(start, stations, max_rotation_rad, max_translation_m)


# =========================================================================================== estimate
def estimate_from_probe(
    gripper2base,
    target2cam,
    setup: str,
    guess=None,
    method: str = "ml",
    sigma=None,
) -> ProbeEstimate:
    """X and Y from every probe station (translation stage and rotation stage).

    Station 0 must be the start: the stations with its flange rotation (within
    :data:`PURE_TRANSLATION_TOLERANCE_RAD`) are the translation stage, and give R_X by
    :func:`rotation_from_translations` when there are at least three of them (a cross-check of the
    full solve, and what :func:`rotation_probe` is built from). Chen's verdict
    (:func:`hecal.calibration.analysis.analyze`) must be ``unique``. Stations whose loop the others
    cannot predict are screened out (:func:`hecal.calibration.pipeline.loop_outliers`), then
    :func:`hecal.calibrate` solves the rest (``method``, default ``ml``, which refines the better
    of Tsai & Lenz's and Chen's closed forms).

    The ML solve is not re-seeded from the translation stage's R_X or from ``guess``: started
    there it converged to the same answer as from the closed form (within 0.02 mrad and 0.01 mm
    on 40 cells per setup), so a seed would add nothing.

    Args:
        gripper2base: ``(N, 4, 4)`` probe flange poses, the start first.
        target2cam: ``(N, 4, 4)`` the target poses measured there.
        setup: ``eye-in-hand`` or ``eye-to-hand``.
        guess: optional ``(4, 4)`` X (e.g. from CAD) that :func:`rotation_probe` was built from
            instead of a translation stage; the answer is checked against it (a warning).
        method: as :func:`hecal.calibrate`.
        sigma: optional :class:`NoiseModel` for the solve and the analysis (default: estimated).

    Raises:
        DegenerateMotionError: the probe cannot determine X (the message says which motion to add),
            or its translations are parallel or too small.
        BadInputError: malformed poses, fewer than 3 stations.
    """
    check_setup(setup)
    g = check_transforms(gripper2base, "gripper2base")
    c = check_transforms(target2cam, "target2cam")
    if len(g) != len(c):
        raise BadInputError(f"{len(g)} flange poses but {len(c)} target poses: every station needs both")
    if len(g) < 3:
        raise BadInputError(f"{len(g)} probe station(s): the probe needs the start and at least two motions")
    noise = NoiseModel.from_any(sigma)
    guess_x = None if guess is None else check_transform(guess, "guess")
    warnings: list[str] = []

    turned = rotation_angle(np.swapaxes(g[:1, :3, :3], 1, 2) @ g[:, :3, :3])
    translation_stage = np.flatnonzero(turned <= PURE_TRANSLATION_TOLERANCE_RAD)
    r_trans = rms_trans = None
    if len(translation_stage) >= 3:
        r_trans, rms_trans = rotation_from_translations(g[translation_stage], c[translation_stage], setup, noise)
    elif guess_x is None:
        warnings.append(
            "no translation stage (fewer than 3 stations share the start's flange rotation): R_X comes from "
            "the small rotations alone"
        )

    if len(translation_stage) == len(g):
        # said here, in the probe's words: which stage is missing
        raise DegenerateMotionError(
            f"the {len(g)} probe stations differ by pure translations only, which fix the camera's rotation "
            "but not its position: add the rotation stage (rotation_probe), turns about two different axes"
        )
    analysis = analyze(g, c, setup, noise)
    if not analysis.determined:
        raise DegenerateMotionError(f"the probe cannot determine the hand-eye transform: {analysis.message}", analysis)
    rejected = loop_outliers(g, c, setup, list(range(len(g))))
    used = [i for i in range(len(g)) if i not in rejected]
    result = calibrate(g[used], c[used], setup, method=method, sigma=noise)
    x, y = result.transform, result.fixed
    if r_trans is not None:
        off = float(rotation_angle(r_trans.T @ x[:3, :3]))
        if off > math.radians(2.0):
            warnings.append(
                f"the rotation from the translations and the full solve differ by {math.degrees(off):.1f} deg: "
                "check the station records"
            )
    if guess_x is not None:
        d_rot, d_trans = transform_distance(guess_x, x)
        if d_rot > GUESS_WARNING_RAD or d_trans > GUESS_WARNING_M:
            warnings.append(
                f"the probe's X is {math.degrees(d_rot):.1f} deg and {d_trans * 1e3:.0f} mm from the guess: "
                "check the guess (CAD frames, units)"
            )
    if rejected:
        warnings.append(
            "stations " + ", ".join(str(i) for i in rejected)
            + " do not fit the others (held out, their camera pose is mispredicted) and were left out"
        )
    warnings.extend(w for w in result.warnings if w not in warnings)
    return ProbeEstimate(
        hand_eye=x,
        fixed=y,
        verdict=analysis.verdict,
        determined=analysis.determined,
        residual_rotation_rad=result.residual_rotation_rad,
        residual_translation_m=result.residual_translation_m,
        stations=len(used),
        setup=setup,
        frames=FRAMES[setup][0],
        fixed_frames=FRAMES[setup][1],
        method=method,
        translation_rotation=r_trans,
        translation_rms_m=rms_trans,
        stations_used=used,
        stations_rejected=rejected,
        covariance=result.covariance,
        warnings=warnings,
    )
