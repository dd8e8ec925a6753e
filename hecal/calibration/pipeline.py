"""``hecal.calibrate``: one function in front of every solver.

Flow: validate the stations -> motion analysis (Chen, Sec. 5; raises on a degenerate set) ->
drop the stations that break the screw invariants -> solve -> per-station residuals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hecal.calibration.analysis import MotionAnalysis, analyze, require_unique
from hecal.calibration.noise_choice import MIN_STATIONS as CHOICE_MIN_STATIONS
from hecal.calibration.noise_choice import (
    SPLIT_CHOSEN_OVER_MEASURED,
    SPLIT_NOT_IDENTIFIED,
    NoiseChoice,
    PoseNoise,
    candidates,
    choose_noise,
    solve_candidate,
)
from hecal.calibration.solvers import CLOSED_FORMS, METHODS, OPENCV_METHODS, solve_closed_form
from hecal.calibration.solvers.ml import refine_ml
from hecal.calibration.solvers.tsai import solve_tsai
from hecal.errors import BadInputError, SolverError
from hecal.geometry.motions import FRAMES, check_setup, robot_side
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import (
    average_transforms,
    check_transforms,
    invert,
    quaternion_xyzw_from_matrix,
    transform_distance,
)

#: Translations above this (m) are implausible for a robot cell: probably millimetres.
MAX_PLAUSIBLE_TRANSLATION_M = 20.0
MIN_STATIONS = 3
#: Loop-residual outliers (see :func:`loop_outliers`): held-out residual over the others' median.
LOOP_OUTLIER_RATIO = 7.5
LOOP_SUSPECT_RATIO = 3.0
LOOP_MIN_STATIONS = 6
#: A held-out station missed by less than this (rad, m) is no outlier, whatever the others' median:
#: an arm's own kinematic error makes stations far from a tight cluster (a probe's) miss by that much.
LOOP_MIN_MISS_ROT_RAD = 5e-3
LOOP_MIN_MISS_TRANS_M = 2e-3
#: An OpenCV answer whose loops spread this many times more than Tsai's is refused.
OPENCV_SANITY_RATIO = 5.0
#: Residual floors (rad, m) so that noise-free data never yields outliers from rounding.
LOOP_FLOOR_ROT_RAD = 1e-7
LOOP_FLOOR_TRANS_M = 1e-7


@dataclass
class CalibrationResult:
    """The answer of :func:`calibrate`.

    Attributes:
        transform: ``(4, 4)`` ``cam2gripper`` (eye-in-hand) or ``cam2base`` (eye-to-hand), m.
        frames: ``"cam2gripper"`` or ``"cam2base"``; ``setup``, ``method`` as asked.
        fixed: ``(4, 4)`` the other unknown of the loop: ``target2base`` or ``target2gripper``.
        fixed_frames: its name.
        pairs: ``(P, 2)`` station pairs the solver used (original station indices).
        stations_used: indices of the stations solved on.
        stations_rejected: station index -> reason.
        residual_rotation_rad / residual_translation_m: ``(N_used,)`` per used station, the
            difference between the measured ``target2cam`` and the one predicted from the robot
            pose, ``X`` and ``fixed``.
        analysis: the :class:`MotionAnalysis` of the stations used.
        covariance: ``(6, 6)`` covariance of ``transform`` (rotation rad^2 then translation m^2,
            local perturbation), ``ml`` only.
        noise: the noise model used or estimated (``ml`` only).
        robot_corrections: ``(N_used, 6)`` flange-pose errors the ``ml`` solve removed (rad, m).
        noise_choice: which candidate noise model the ``ml`` solve used and why
            (:mod:`hecal.calibration.noise_choice`), when it was chosen by held-out prediction.
        camera_noise_measured: the camera side of ``noise`` came from the stations' pose covariances.
        noise_split: a sentence when the robot/camera split of ``noise`` is not measured (pose
            pairs without covariance), else None.
        arm_error: the arm's kinematic-error fit when one was asked for.
        pixel_choice: whether the pixel refinement predicted held-out frames better
            (:func:`hecal.calibration.pixels.refined_where_it_predicts_better`), when that was tried.
    """

    transform: np.ndarray
    frames: str
    setup: str
    method: str
    fixed: np.ndarray
    fixed_frames: str
    pairs: np.ndarray
    stations_used: list
    stations_rejected: dict
    residual_rotation_rad: np.ndarray
    residual_translation_m: np.ndarray
    analysis: MotionAnalysis
    covariance: np.ndarray | None = None
    noise: NoiseModel | None = None
    noise_estimated: bool = False
    robot_corrections: np.ndarray | None = None
    warnings: list = field(default_factory=list)
    noise_choice: NoiseChoice | None = None
    camera_noise_measured: bool = False
    noise_split: str | None = None
    arm_error: object | None = None  # an ArmErrorFit (hecal.calibration.arm_error) when one was asked for
    pixel_choice: object | None = None  # a PixelChoice (hecal.calibration.pixels) when the refinement was tried

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        return quaternion_xyzw_from_matrix(self.transform[:3, :3])

    @property
    def translation_m(self) -> np.ndarray:
        return self.transform[:3, 3].copy()

    def to_dict(self, station_names=None) -> dict:
        """The JSON form of ``hecal solve --json`` (metres, radians)."""
        name = (lambda i: station_names[i]) if station_names is not None else (lambda i: i)
        out = {
            "transform": self.transform.tolist(),
            "frames": self.frames,
            "setup": self.setup,
            "method": self.method,
            "quaternion_xyzw": self.quaternion_xyzw.tolist(),
            "translation_m": self.translation_m.tolist(),
            "stations_used": [name(i) for i in self.stations_used],
            "stations_rejected": {str(name(i)): r for i, r in self.stations_rejected.items()},
            "pairs_used": [[name(int(i)), name(int(j))] for i, j in self.pairs],
            "residuals": [
                {"station": name(i), "rotation_rad": float(r), "translation_m": float(t)}
                for i, r, t in zip(
                    self.stations_used, self.residual_rotation_rad, self.residual_translation_m
                )
            ],
            "fixed_transform": {"frames": self.fixed_frames, "transform": self.fixed.tolist()},
            "analysis": self.analysis.to_dict(),
            "warnings": list(self.warnings),
        }
        if self.covariance is not None:
            std = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
            out["std_rotation_rad"] = std[:3].tolist()
            out["std_translation_m"] = std[3:].tolist()
            out["covariance_6x6"] = np.asarray(self.covariance, dtype=float).tolist()
        if self.noise is not None:
            out["noise"] = {**self.noise.to_dict(), "estimated": self.noise_estimated,
                            "camera_measured": self.camera_noise_measured}
            if self.arm_error is not None and self.arm_error.used and self.arm_error.noise is not None:
                out["noise"]["after_arm_error"] = True  # the robot's left once the arm error is corrected
            if self.noise_estimated:  # a given model's split is the user's
                out["noise"]["split_identified"] = self.noise_split is None
            if self.noise_split is not None:
                out["noise"]["split"] = self.noise_split
        if self.noise_choice is not None:
            out["noise_choice"] = self.noise_choice.to_dict()
        if self.arm_error is not None:
            out["arm_error"] = self.arm_error.to_dict()
        if self.pixel_choice is not None:
            out["pixel_refinement"] = self.pixel_choice.to_dict()
        return out


def calibrate(
    gripper2base,
    target2cam,
    setup: str = "eye-in-hand",
    method: str = "ml",
    sigma=None,
    reject_outliers: bool = True,
    station_names=None,
    pose_noise: PoseNoise | None = None,
    joints_rad=None,
    arm_kinematics=None,
    arm_error: str = "none",
    noise_model: str | None = None,
) -> CalibrationResult:
    """Solve AX = XB for the hand-eye transform.

    Args:
        gripper2base: ``(N, 4, 4)`` flange poses in the robot base frame (m).
        target2cam: ``(N, 4, 4)`` calibration-target poses in the camera frame (m).
        setup: ``"eye-in-hand"`` (X = ``cam2gripper``) or ``"eye-to-hand"`` (X = ``cam2base``).
        method: one of :data:`hecal.calibration.solvers.METHODS`; ``"ml"`` (default) refines the best
            closed form by maximum likelihood.
        sigma: optional :class:`NoiseModel` (or dict / 4 values: robot rot rad, robot trans m,
            camera rot rad, camera trans m) used by ``ml`` and the analysis thresholds.
        reject_outliers: drop stations that break the screw invariants, or whose camera pose the
            other stations mispredict (:func:`loop_outliers`); they are named in the result.
        station_names: optional names for messages and output (default: indices).
        pose_noise: the stations' measured target-pose noise (:class:`PoseNoise`, image data): without
            ``sigma`` the ``ml`` solve takes the camera's noise from it and estimates the robot's.
        joints_rad, arm_kinematics, arm_error: the encoder joints ``(N, 6)`` rad, the arm's nominal
            DH table (:data:`hecal.cell.ur_kinematics.ARM_MODELS`) and ``joint-offsets`` or
            ``auto`` to solve the arm's kinematic error too (:mod:`hecal.calibration.arm_error`).
        noise_model: without ``sigma``, the ``ml`` solve's noise model by name (one of
            :func:`hecal.calibration.noise_choice.candidates`, e.g. another solve's chosen one)
            instead of choosing it; a name that does not apply to these data is chosen as without.

    Without ``sigma``, ``ml`` chooses its noise model among candidates by leave-one-out prediction
    (:func:`hecal.calibration.noise_choice.choose_noise`) from :data:`CHOICE_MIN_STATIONS` stations on.

    Raises:
        BadInputError: malformed or implausible poses, too few stations.
        DegenerateMotionError: the motions cannot determine X (the message says what to add).
    """
    check_setup(setup)
    if method not in METHODS:
        raise BadInputError(f"method {method!r} is unknown: choose one of {', '.join(METHODS)}")
    sigma = NoiseModel.from_any(sigma)
    gripper2base = check_transforms(gripper2base, "gripper2base")
    target2cam = check_transforms(target2cam, "target2cam")
    check_stations(gripper2base, target2cam)
    check_distances(gripper2base, target2cam)
    n = len(gripper2base)
    names = list(station_names) if station_names is not None else list(range(n))

    first = analyze(gripper2base, target2cam, setup, sigma, names)
    rejected, misfits = {}, {}
    if reject_outliers:
        rejected.update(first.outliers)
        if first.determined:
            misfits = loop_outliers(gripper2base, target2cam, setup, names, set(rejected))
            rejected.update(misfits)
    used = [i for i in range(n) if i not in rejected]
    g, c = gripper2base[used], target2cam[used]
    analysis = analyze(g, c, setup, sigma, [names[i] for i in used]) if rejected else first
    require_unique(analysis)
    warnings = list(first.warnings) + [w for w in analysis.warnings if w not in first.warnings]
    if misfits:
        warnings.append(
            "stations " + ", ".join(str(names[i]) for i in misfits)
            + " do not fit the others (held out, their camera pose is mispredicted) and were left out"
        )

    robot = robot_side(g, setup)
    covariance = noise = corrections = choice = None
    if pose_noise is not None and len(pose_noise) != n:
        raise BadInputError(f"pose_noise holds {len(pose_noise)} stations, the poses {n}")
    measured = method == "ml" and sigma is None and pose_noise is not None
    measured_covariance = pose_noise.covariance if measured else None  # for the arm error, whatever ml chooses
    split = None
    if method == "ml":
        x, pairs = _best_closed_form(g, c, setup)
        used_noise = pose_noise.subset(used) if measured else None
        given = dict(candidates(used_noise is not None)).get(noise_model, False) if sigma is None else False
        if given is not False:
            solution = solve_candidate(g, c, setup, x, given, used_noise)
            measured = measured and given is None
        elif sigma is None and len(used) >= CHOICE_MIN_STATIONS:
            solution, choice = choose_noise(g, c, setup, x, used_noise)
            measured = measured and choice.chosen == choice.own
        else:
            solution = refine_ml(g, c, setup, x, sigma,
                                 camera_covariance=None if used_noise is None else used_noise.covariance)
        if sigma is None and not measured:
            split = SPLIT_CHOSEN_OVER_MEASURED if pose_noise is not None else SPLIT_NOT_IDENTIFIED.format(
                how="the likelihood's guess" if choice is None and given is False else "chosen by held-out prediction")
        x, fixed = solution.transform, solution.fixed
        covariance, noise, corrections = (
            solution.covariance[:6, :6],
            solution.noise,
            solution.robot_corrections,
        )
    else:
        x, pairs = solve_closed_form(method, robot, c)
        if method in OPENCV_METHODS:
            _check_opencv_answer(method, robot, c, x)
        fixed = average_transforms(robot @ x @ c)
    rot_res, trans_res = transform_distance(c, invert(x) @ invert(robot) @ fixed)
    used_idx = np.asarray(used)
    result = CalibrationResult(
        transform=x,
        frames=FRAMES[setup][0],
        setup=setup,
        method=method,
        fixed=fixed,
        fixed_frames=FRAMES[setup][1],
        pairs=used_idx[np.asarray(pairs, dtype=int)].reshape(-1, 2),
        stations_used=used,
        stations_rejected=rejected,
        residual_rotation_rad=rot_res,
        residual_translation_m=trans_res,
        analysis=analysis,
        covariance=covariance,
        noise=noise,
        noise_estimated=method == "ml" and sigma is None,
        robot_corrections=corrections,
        warnings=warnings,
        noise_choice=choice,
        camera_noise_measured=measured,
        noise_split=split,
    )
    if arm_error == "none":
        return result
    from hecal.calibration.arm_error import with_arm_error

    fold_noise = pose_noise.subset(used) if measured_covariance is not None else None
    fold_model = choice.chosen if choice is not None else noise_model

    def solve_x(train):
        # each fold is solved under the answer's noise model, not a choice of its own
        subset = calibrate(g[train], c[train], setup, method, sigma, reject_outliers=False,
                           pose_noise=None if fold_noise is None else fold_noise.subset(train), noise_model=fold_model)
        return subset.transform, subset.fixed

    return with_arm_error(result, gripper2base, target2cam, joints_rad, arm_kinematics, arm_error, solve_x,
                          measured_covariance)


#: Below this, at every station, a flange-to-base or target-to-camera distance is not metres (m).
MIN_PLAUSIBLE_DISTANCE_M = 0.02


def check_stations(gripper2base: np.ndarray, target2cam: np.ndarray) -> None:
    """Station-set checks common to every entry point: counts, matching lengths, units."""
    if len(gripper2base) != len(target2cam):
        raise BadInputError(
            f"{len(gripper2base)} robot poses but {len(target2cam)} target poses: "
            "every station needs both"
        )
    if len(gripper2base) < MIN_STATIONS:
        raise BadInputError(
            f"{len(gripper2base)} station(s) given: hand-eye calibration needs at least "
            f"{MIN_STATIONS}, rotated about two different axes (10 to 20 is typical)"
        )
    for name, stack in (("gripper2base", gripper2base), ("target2cam", target2cam)):
        largest = float(np.max(np.abs(stack[:, :3, 3])))
        if largest > MAX_PLAUSIBLE_TRANSLATION_M:
            raise BadInputError(
                f"{name} translations reach {largest:g}: that is not metres for a robot cell; "
                "if they are millimetres, divide by 1000 (hecal solve --units mm)"
            )


def check_distances(gripper2base: np.ndarray, target2cam: np.ndarray) -> None:
    """Refuse a station set whose flange-to-base and target-to-camera distances are both under
    :data:`MIN_PLAUSIBLE_DISTANCE_M` at every station: metres read as millimetres on both sides,
    which the loop cannot tell (one side alone breaks Chen's invariants and
    :mod:`hecal.calibration.mismatch` names it)."""
    farthest = [float(np.max(np.linalg.norm(stack[:, :3, 3], axis=1))) for stack in (gripper2base, target2cam)]
    if max(farthest) < MIN_PLAUSIBLE_DISTANCE_M:
        raise BadInputError(
            f"the flange is at most {farthest[0] * 1e3:.3g} mm from the base and the target at most "
            f"{farthest[1] * 1e3:.3g} mm from the camera at every station, which no cell has: if the values are "
            "metres written as millimetres (a _mm header, or --units mm), give them as metres"
        )


def loop_outliers(gripper2base, target2cam, setup: str, names, excluded=frozenset()) -> dict:
    """Stations whose camera pose the other stations cannot predict: station index -> reason.

    The screw invariants miss some errors (a flange pose off by a motion that keeps theta and d);
    the loop ``M_i X C_i = Y`` does not. Stations whose in-sample loop residual exceeds
    :data:`LOOP_SUSPECT_RATIO` times the median are held out one at a time: X and Y are solved
    (Tsai) on the others and the held-out station's loop residual is compared with theirs. It is
    an outlier when it exceeds :data:`LOOP_OUTLIER_RATIO` times their median, in rotation or in
    translation. At most a minority is named, worst first.
    """
    n = len(gripper2base)
    keep = [i for i in range(n) if i not in excluded]
    if len(keep) < LOOP_MIN_STATIONS:
        return {}
    robot = robot_side(gripper2base, setup)

    def residuals(fit_on):
        x, _ = solve_tsai(robot[fit_on], target2cam[fit_on])
        loops = robot @ x @ target2cam
        return transform_distance(loops, average_transforms(loops[fit_on])[None])

    rot, trans = residuals(keep)
    floor_rot, floor_trans = LOOP_FLOOR_ROT_RAD, LOOP_FLOOR_TRANS_M
    ratio = np.maximum(
        rot / (np.median(rot[keep]) + floor_rot), trans / (np.median(trans[keep]) + floor_trans)
    )
    suspects = [i for i in np.argsort(-ratio) if i in keep and ratio[i] > LOOP_SUSPECT_RATIO]
    outliers = {}
    for k in suspects[: (len(keep) - 3) // 2]:
        others = [i for i in keep if i != k and i not in outliers]
        rot, trans = residuals(others)
        med_rot, med_trans = np.median(rot[others]), np.median(trans[others])
        if rot[k] > max(LOOP_OUTLIER_RATIO * med_rot, LOOP_MIN_MISS_ROT_RAD) + floor_rot or \
                trans[k] > max(LOOP_OUTLIER_RATIO * med_trans, LOOP_MIN_MISS_TRANS_M) + floor_trans:
            outliers[int(k)] = (
                f"station {names[k]} does not fit the others: held out, its camera pose is "
                f"predicted {rot[k] * 1e3:.2f} mrad / {trans[k] * 1e3:.2f} mm off, against a "
                f"median of {med_rot * 1e3:.2f} mrad / {med_trans * 1e3:.2f} mm for the others: "
                "pose read before the arm settled, or a wrong target detection?"
            )
    return outliers


def loop_rms(robot, target2cam, x) -> tuple[float, float]:
    """RMS rotation (rad) and translation (m) spread of the loops ``M_i X C_i`` about their mean."""
    loops = robot @ x @ target2cam
    rot, trans = transform_distance(loops, average_transforms(loops)[None])
    return float(np.sqrt(np.mean(rot**2))), float(np.sqrt(np.mean(trans**2)))


def _check_opencv_answer(method, robot, target2cam, x) -> None:
    """Refuse an OpenCV answer that closes the station loops far worse than Tsai's closed form.

    Some of OpenCV's methods break down on valid motion sets (Andreff's joint linear system on
    rotations about one point, Daniilidis' quaternion branch under noise) and return a wrong
    transform without an error.
    """
    rot, trans = loop_rms(robot, target2cam, x)
    ref_rot, ref_trans = loop_rms(robot, target2cam, solve_tsai(robot, target2cam)[0])
    if rot > OPENCV_SANITY_RATIO * ref_rot + 1e-6 or trans > OPENCV_SANITY_RATIO * ref_trans + 1e-6:
        raise SolverError(
            f"OpenCV's {method} answer does not close the station loops (RMS {rot * 1e3:.2f} mrad, "
            f"{trans * 1e3:.2f} mm against {ref_rot * 1e3:.2f} mrad, {ref_trans * 1e3:.2f} mm for tsai): "
            "these motions defeat it; use method 'ml', 'tsai' or 'chen'"
        )


def _best_closed_form(g, c, setup):
    """The closed form (Tsai or Chen) whose X closes the station loops best."""
    robot = robot_side(g, setup)
    reach = max(float(np.median(np.linalg.norm(c[:, :3, 3], axis=1))), 1e-3)
    best = None
    for method in CLOSED_FORMS:
        x, pairs = solve_closed_form(method, robot, c)
        rot, trans = loop_rms(robot, c, x)
        score = rot**2 + (trans / reach) ** 2
        if best is None or score < best[0]:
            best = (score, x, pairs)
    return best[1], best[2]
