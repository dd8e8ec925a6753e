"""Verification by predicting held-out camera poses (Tsai & Lenz 1989, Sec. IV-B).

Residuals on the stations a solver used can be small while the answer is wrong. So: calibrate on
a subset of the stations, take the far side of the loop (``target2base`` for eye-in-hand,
``target2gripper`` for eye-to-hand) as the rotation-averaged estimate over that subset, predict the
camera pose at every held-out station from its robot pose alone,

    target2cam_predicted_k = inv(X) @ inv(M_k) @ Y,

and compare with the measured one. The errors (mrad, mm) are what the calibration will do on new
robot poses. (With ``method="ml"`` the far side is the maximum-likelihood Y, which is that average
weighted by each station's noise; the closed forms take the plain rotation average.)

What is here:

* :func:`verify_holdout`: one split (every third station held out), the errors per held-out
  station, their RMS and max, the predicted error beside them (:mod:`hecal.calibration.uncertainty`:
  the error of a camera pose predicted at a new station, from hecal's noise model; Tsai & Lenz's
  eqs. 28-32 give the error of X itself, and Sec. IV-B notes the measured error also holds the
  robot's own positioning error), Tsai & Lenz's own prediction of the error of X beside it
  (:mod:`hecal.calibration.tsai_lenz_errors`), both also as a ratio to the measured RMS, and, for image sessions, the
  reprojection error (px) of the target features predicted at the held-out stations, which needs
  no ground truth and is what a vision task on the calibrated cell will feel;
* :func:`table_against_n`: the paper's table: calibrate on N = 4, 6, 8, ... stations (up to half
  of them) spread over the run, verify on all the rest;
* :func:`cross_validate`: k-fold (interleaved folds) and leave-one-out cross-validation: every
  station predicted once by a calibration that did not see it, and stations whose prediction
  error is an outlier named (:func:`prediction_outliers`);
* :func:`verify`: all of it plus the uncertainty of the result
  (:func:`hecal.calibration.uncertainty.result_uncertainty`)
  as one :class:`Verification`; :func:`verify_pose_pairs` and :func:`verify_session` run it on a pose
  file or a session folder (``hecal verify``).

Too few stations for a part gives a :class:`~hecal.errors.BadInputError` that says how many are
needed (in a :class:`Verification`, that message stands in the part's place).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hecal.calibration.consistency import TOLERANCE, ConsistencyTest, discrepancy_test, error_size_test
from hecal.calibration.noise_choice import PoseNoise
from hecal.calibration.options import DEFAULT_FOLDS
from hecal.calibration.pipeline import CalibrationResult, calibrate
from hecal.calibration.solvers.ml import refine_ml
from hecal.calibration.solvers.reprojection import frame_rms
from hecal.calibration.tsai_lenz_errors import TsaiLenzPrediction, predict_tsai_lenz
from hecal.calibration.uncertainty import (
    BOOTSTRAP_RESAMPLES,
    Uncertainty,
    far_above_warning,
    predict_holdout,
    result_uncertainty,
)
from hecal.errors import BadInputError, HecalError
from hecal.geometry.motions import EYE_IN_HAND, robot_side
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert, transform_distance

#: Fewest stations to solve on for a hold-out check (3 solve; a fourth keeps the verdict robust).
MIN_TRAIN = 4
#: Spread subsets per N in :func:`table_against_n` (their errors are pooled).
DEFAULT_SUBSETS = 3
#: A station's normalised prediction error (error / its predicted RMS) over the other stations'
#: median makes it an outlier above this ratio ...
OUTLIER_RATIO = 4.0
#: ... when it is also this many times its own predicted RMS error.
OUTLIER_MIN_Z = 3.0
#: Floors (mrad, mm) on the predicted errors used to normalise, so noise-free data yields no outliers.
_FLOOR_MRAD = 1e-4
_FLOOR_MM = 1e-4


def _rms(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if len(values) else float("nan")


def _max(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(values.max()) if len(values) else float("nan")


def _namer(station_names):
    return (lambda i: station_names[i]) if station_names is not None else (lambda i: int(i))


def _list(values):
    return None if values is None else np.asarray(values, dtype=float).tolist()


@dataclass
class HoldoutVerification:
    """Prediction errors at held-out stations.

    Attributes:
        train / test: station indices solved on and predicted.
        rotation_mrad / translation_mm: ``(len(test),)`` errors of the predicted camera poses.
        method: the solver used on the training stations.
        predicted_rotation_mrad / predicted_translation_mm: ``(len(test),)`` the predicted RMS
            error of each (:func:`hecal.calibration.uncertainty.predict_holdout`), or None.
        reprojection_rms_px: ``(len(test),)`` reprojection RMS (px) of each held-out station's
            detected features under its predicted camera pose (image sessions), or None.
        noise: the noise model of the prediction; noise_estimated: estimated on the training stations.
        warnings: sentences for the user (a measured error far above the prediction).
        tsai_lenz: Tsai & Lenz's predicted error of X on the training stations under the same noise
            (:mod:`hecal.calibration.tsai_lenz_errors`), or None.
    """

    train: list
    test: list
    rotation_mrad: np.ndarray
    translation_mm: np.ndarray
    method: str
    predicted_rotation_mrad: np.ndarray | None = None
    predicted_translation_mm: np.ndarray | None = None
    reprojection_rms_px: np.ndarray | None = None
    noise: NoiseModel | None = None
    noise_estimated: bool = False
    warnings: list = field(default_factory=list)
    tsai_lenz: TsaiLenzPrediction | None = None

    @property
    def rms_rotation_mrad(self) -> float:
        return float(np.sqrt(np.mean(self.rotation_mrad**2)))

    def ratios_to_measured(self, rotation_mrad: float | None, translation_mm: float | None) -> dict:
        """``{"rotation": r, "translation": t}``: a predicted RMS error over the measured hold-out RMS
        (above 1: the prediction is the larger); None where either is missing or the measured is 0."""
        def ratio(predicted, measured):
            ok = predicted is not None and np.isfinite(predicted) and measured > 0
            return float(predicted / measured) if ok else None

        return {"rotation": ratio(rotation_mrad, self.rms_rotation_mrad),
                "translation": ratio(translation_mm, self.rms_translation_mm)}

    @property
    def rms_translation_mm(self) -> float:
        return float(np.sqrt(np.mean(self.translation_mm**2)))

    @property
    def predicted_rms_rotation_mrad(self) -> float | None:
        return None if self.predicted_rotation_mrad is None else _rms(self.predicted_rotation_mrad)

    @property
    def predicted_rms_translation_mm(self) -> float | None:
        return None if self.predicted_translation_mm is None else _rms(self.predicted_translation_mm)

    @property
    def rms_reprojection_px(self) -> float | None:
        return None if self.reprojection_rms_px is None else _rms(self.reprojection_rms_px)

    def to_dict(self, station_names=None) -> dict:
        name = _namer(station_names)
        out = {
            "method": self.method,
            "stations_solved_on": [name(i) for i in self.train],
            "stations_predicted": [name(i) for i in self.test],
            "rotation_mrad": self.rotation_mrad.tolist(),
            "translation_mm": self.translation_mm.tolist(),
            "rms_rotation_mrad": self.rms_rotation_mrad,
            "rms_translation_mm": self.rms_translation_mm,
            "max_rotation_mrad": float(self.rotation_mrad.max()),
            "max_translation_mm": float(self.translation_mm.max()),
        }
        if self.predicted_rotation_mrad is not None:
            out.update({
                "predicted_rotation_mrad": _list(self.predicted_rotation_mrad),
                "predicted_translation_mm": _list(self.predicted_translation_mm),
                "predicted_rms_rotation_mrad": self.predicted_rms_rotation_mrad,
                "predicted_rms_translation_mm": self.predicted_rms_translation_mm,
                "predicted_ratio_to_measured": self.ratios_to_measured(self.predicted_rms_rotation_mrad,
                                                                       self.predicted_rms_translation_mm),
            })
        if self.tsai_lenz is not None:
            tl = self.tsai_lenz.to_dict()
            out["tsai_lenz"] = {**tl, "ratio_to_measured": self.ratios_to_measured(tl["rotation_mrad"],
                                                                                   tl["translation_mm"])}
        if self.noise is not None:
            out["prediction_noise"] = {**self.noise.to_dict(), "estimated": self.noise_estimated}
        if self.reprojection_rms_px is not None:
            out.update({
                "reprojection_rms_px": _list(self.reprojection_rms_px),
                "rms_reprojection_px": self.rms_reprojection_px,
                "max_reprojection_px": _max(self.reprojection_rms_px),
            })
        out["warnings"] = list(self.warnings)
        return out


def holdout_split(n_stations: int, every: int = 3) -> tuple[list, list]:
    """Every ``every``-th station held out (spread over the run), the rest solved on."""
    if n_stations < MIN_TRAIN + 1:
        raise BadInputError(
            f"{n_stations} stations are too few to hold any out: verification needs at least {MIN_TRAIN + 1} "
            f"({MIN_TRAIN} to solve on, 1 to predict); record more stations"
        )
    test = list(range(every - 1, n_stations, every))
    while n_stations - len(test) < MIN_TRAIN:
        test.pop()
    train = [i for i in range(n_stations) if i not in test]
    return train, test


# ------------------------------------------------------------------------------- one split


@dataclass
class _Fit:
    """A calibration on training stations and what predicting from it needs."""

    result: CalibrationResult
    noise: NoiseModel
    noise_estimated: bool


def _fit(gripper2base, target2cam, train, setup, method, sigma, pose_noise=None, noise_model=None) -> _Fit:
    """Calibrate on ``train``; ``noise_model`` the answer's chosen noise model (a name of
    :func:`hecal.calibration.noise_choice.candidates`), which the training set is solved under
    instead of choosing its own, so the check tests the model the answer used."""
    result = calibrate(gripper2base[train], target2cam[train], setup=setup, method=method, sigma=sigma,
                       reject_outliers=False, pose_noise=None if pose_noise is None else pose_noise.subset(train),
                       noise_model=noise_model)
    noise, estimated = result.noise, result.noise_estimated
    if noise is None:  # a closed form: the noise of the ml solve from its answer
        noise = NoiseModel.from_any(sigma)
        estimated = noise is None
        if noise is None:
            noise = refine_ml(gripper2base[train], target2cam[train], setup, result.transform).noise
    return _Fit(result, noise, estimated)


def _pose_noise(detections, camera, given: PoseNoise | None = None) -> PoseNoise | None:
    """The stations' measured pose noise on image data (the camera side of the ``ml`` solve's noise):
    ``given`` where the caller has it, else estimated from the detections; None without them."""
    if given is not None:
        return given
    return None if detections is None or camera is None else PoseNoise.from_detections(detections, camera)


def _predicted_target2cam(gripper2base, x, y, setup) -> np.ndarray:
    """``(M, 4, 4)`` target2cam predicted from the flange poses alone: ``inv(X) inv(M_k) Y``."""
    return invert(x)[None] @ invert(robot_side(gripper2base, setup)) @ y


def reprojection_px(predicted_target2cam, detections, camera) -> np.ndarray:
    """``(M,)`` reprojection RMS (px) of each detection's features under the given camera poses.

    ``detections`` are :class:`hecal.vision.detect.Detection` of the same stations, ``camera`` their
    :class:`hecal.vision.intrinsics.CameraIntrinsics` (scaled to each frame's size if it differs).
    """
    from hecal.vision.frames import camera_for

    out = []
    for pose, detection in zip(predicted_target2cam, detections, strict=True):
        cam = camera_for(camera, detection.image_size)
        out.append(frame_rms([np.ascontiguousarray(detection.object_points, dtype=np.float64)],
                             [np.asarray(detection.image_points, dtype=np.float64)], pose[None],
                             cam.camera_matrix, cam.dist_coeffs)[0])
    return np.asarray(out, dtype=float)


def _errors(gripper2base, target2cam, fit: _Fit, train, test, setup, detections=None, camera=None):
    """Measured and predicted errors at ``test`` of the calibration ``fit`` made on ``train``."""
    x, y = fit.result.transform, fit.result.fixed
    predicted = _predicted_target2cam(gripper2base[test], x, y, setup)
    rot, trans = transform_distance(predicted, target2cam[test])
    prediction = predict_holdout(gripper2base[train], target2cam[train], gripper2base[test], target2cam[test],
                                 x, y, setup, fit.noise, fit.noise_estimated)
    reprojection = None
    if detections is not None and camera is not None:
        reprojection = reprojection_px(predicted, [detections[i] for i in test], camera)
    return {
        "rotation_mrad": rot * 1e3,
        "translation_mm": trans * 1e3,
        "predicted_rotation_mrad": prediction.rotation_rad * 1e3,
        "predicted_translation_mm": prediction.translation_m * 1e3,
        "reprojection_rms_px": reprojection,
    }


def verify_holdout(gripper2base, target2cam, setup: str = "eye-in-hand", method: str = "ml", sigma=None,
                   train=None, test=None, detections=None, camera=None, noise_model=None,
                   pose_noise: PoseNoise | None = None) -> HoldoutVerification:
    """Calibrate on ``train`` and predict the camera poses at ``test`` (default: :func:`holdout_split`).

    Args:
        gripper2base, target2cam: ``(N, 4, 4)`` stations (m).
        setup, method, sigma: as :func:`hecal.calibrate` (``sigma`` also sets the prediction's
            noise; without it the noise the ``ml`` solve estimates on the training stations).
        train, test: station indices; default every third station held out.
        detections, camera: the stations' :class:`hecal.vision.detect.Detection` (length N) and their
            :class:`hecal.vision.intrinsics.CameraIntrinsics`: adds the held-out reprojection error (px) of
            the features predicted by the pose-based calibration of the training stations. (Refining
            that calibration on the training pixels first, as ``hecal handeye`` refines its result,
            changed the held-out RMS by under 5 % on dry-runs: the held-out station's own robot error
            dominates.)
        pose_noise: the detections' :class:`PoseNoise` if the caller has it (else estimated from them).

    Raises:
        BadInputError: too few stations to hold any out.
        DegenerateMotionError: the training stations cannot determine X.
    """
    gripper2base = np.asarray(gripper2base, dtype=float)
    target2cam = np.asarray(target2cam, dtype=float)
    if train is None or test is None:
        train, test = holdout_split(len(gripper2base))
    train, test = [int(i) for i in train], [int(i) for i in test]
    if len(train) < MIN_TRAIN or not test:
        raise BadInputError(
            f"a hold-out needs at least {MIN_TRAIN} stations to solve on and 1 to predict: got {len(train)} and "
            f"{len(test)}"
        )
    pose_noise = _pose_noise(detections, camera, pose_noise)
    fit = _fit(gripper2base, target2cam, train, setup, method, sigma, pose_noise, noise_model)
    e = _errors(gripper2base, target2cam, fit, train, test, setup, detections, camera)
    warning = far_above_warning(_rms(e["rotation_mrad"]), _rms(e["translation_mm"]),
                                _rms(e["predicted_rotation_mrad"]), _rms(e["predicted_translation_mm"]),
                                f"{len(test)} held-out stations")
    return HoldoutVerification(
        train, test, e["rotation_mrad"], e["translation_mm"], method, e["predicted_rotation_mrad"],
        e["predicted_translation_mm"], e["reprojection_rms_px"], fit.noise,
        fit.noise_estimated, [warning] if warning else [],
        predict_tsai_lenz(gripper2base[train], target2cam[train], setup, fit.noise),
    )


# ------------------------------------------------------------------------- against N


@dataclass
class SizeRow:
    """One row of the table against N (:func:`table_against_n`).

    Attributes:
        n_train: stations solved on; n_test: stations predicted (per subset); subsets: how many
            spread subsets were solved (their errors are pooled).
        rms_* / max_*: over every prediction of every subset (mrad, mm, px).
        predicted_rms_*: the predicted RMS errors, pooled the same way.
        failed: subsets that could not be solved, with the reason.
    """

    n_train: int
    n_test: int
    subsets: int
    rms_rotation_mrad: float
    rms_translation_mm: float
    max_rotation_mrad: float
    max_translation_mm: float
    predicted_rms_rotation_mrad: float
    predicted_rms_translation_mm: float
    rms_reprojection_px: float | None = None
    failed: list = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {
            "n_train": self.n_train,
            "n_test": self.n_test,
            "subsets": self.subsets,
            "rms_rotation_mrad": self.rms_rotation_mrad,
            "rms_translation_mm": self.rms_translation_mm,
            "max_rotation_mrad": self.max_rotation_mrad,
            "max_translation_mm": self.max_translation_mm,
            "predicted_rms_rotation_mrad": self.predicted_rms_rotation_mrad,
            "predicted_rms_translation_mm": self.predicted_rms_translation_mm,
        }
        if self.rms_reprojection_px is not None:
            out["rms_reprojection_px"] = self.rms_reprojection_px
        if self.failed:
            out["failed"] = list(self.failed)
        return out


def sizes_against_n(n_stations: int) -> list[int]:
    """N = 4, 6, 8, ... up to half the stations (Tsai & Lenz's table); raises when there are too few."""
    sizes = list(range(MIN_TRAIN, n_stations // 2 + 1, 2))
    if not sizes:
        raise BadInputError(
            f"{n_stations} stations are too few for the table against N: it solves on N = {MIN_TRAIN}, 6, 8, ... "
            f"up to half the stations and verifies on the rest, so it needs at least {2 * MIN_TRAIN}"
        )
    return sizes


def spread_subsets(n_stations: int, size: int, count: int = DEFAULT_SUBSETS) -> list[list[int]]:
    """Up to ``count`` distinct subsets of ``size`` stations, each spread evenly over the run.

    Subset ``j`` takes stations ``floor(k n / size) + s_j``, ``k = 0 .. size - 1``, with shifts
    ``s_j`` spread over one step ``n / size``; duplicates are dropped.
    """
    step = n_stations / size
    out = []
    for j in range(count):
        shift = int(round(j * step / count))
        subset = sorted({(int(np.floor(k * step)) + shift) % n_stations for k in range(size)})
        if len(subset) == size and subset not in out:
            out.append(subset)
    return out


def table_against_n(gripper2base, target2cam, setup: str = EYE_IN_HAND, method: str = "ml", sigma=None,
                    sizes=None, subsets: int = DEFAULT_SUBSETS, detections=None, camera=None,
                    noise_model=None, pose_noise: PoseNoise | None = None) -> list[SizeRow]:
    """Tsai & Lenz's verification table (Sec. IV-B): calibrate on N stations, verify on the rest.

    For every N of ``sizes`` (default :func:`sizes_against_n`: 4, 6, ... up to half the stations),
    ``subsets`` subsets of N stations spread over the run (:func:`spread_subsets`) are solved,
    each predicts the camera pose at every station it did not use, and the errors are pooled.
    The paper solves on stations 1..N of 2N and verifies on N+1..2N; here the N are spread over
    the run (a plan's consecutive stations cover only part of its ring) and every other station
    is predicted. With detections and intrinsics, the rows add the held-out reprojection RMS (px)
    of the pose-based calibration.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    n = len(g)
    sizes = sizes_against_n(n) if sizes is None else [int(s) for s in sizes]
    rows = []
    pose_noise = _pose_noise(detections, camera, pose_noise)
    for size in sizes:
        if size < MIN_TRAIN or size >= n:
            raise BadInputError(f"N = {size}: the table solves on {MIN_TRAIN} to {n - 1} of the {n} stations")
        pooled = {k: [] for k in ("rotation_mrad", "translation_mm", "predicted_rotation_mrad",
                                  "predicted_translation_mm", "reprojection_rms_px")}
        solved, failed = 0, []
        for train in spread_subsets(n, size, subsets):
            test = [i for i in range(n) if i not in train]
            try:
                fit = _fit(g, c, train, setup, method, sigma, pose_noise, noise_model)
            except HecalError as exc:
                failed.append(f"stations {train}: {exc}")
                continue
            e = _errors(g, c, fit, train, test, setup, detections, camera)
            solved += 1
            for key, values in pooled.items():
                if e[key] is not None:
                    values.extend(np.asarray(e[key]).tolist())
        rows.append(SizeRow(
            size, n - size, solved, _rms(pooled["rotation_mrad"]), _rms(pooled["translation_mm"]),
            _max(pooled["rotation_mrad"]), _max(pooled["translation_mm"]), _rms(pooled["predicted_rotation_mrad"]),
            _rms(pooled["predicted_translation_mm"]),
            _rms(pooled["reprojection_rms_px"]) if pooled["reprojection_rms_px"] else None, failed,
        ))
    return rows


# ------------------------------------------------------------------------- cross-validation


@dataclass
class CrossValidation:
    """Every station predicted by a calibration that did not see it (:func:`cross_validate`).

    Attributes:
        kind: ``"k-fold"`` or ``"leave-one-out"``; folds: the held-out station indices of each fold.
        rotation_mrad / translation_mm: ``(N,)`` each station's prediction error (NaN if its fold
            could not be solved); predicted_*: ``(N,)`` its predicted RMS error.
        reprojection_rms_px: ``(N,)`` (px, image sessions) or None.
        outliers: station index -> reason (:func:`prediction_outliers`), leave-one-out only: the
            k-fold errors of one fold share that fold's calibration error, so they are not independent.
        failed: fold index -> why it could not be solved.
        warnings: a measured error far above the prediction.
    """

    kind: str
    folds: list
    rotation_mrad: np.ndarray
    translation_mm: np.ndarray
    predicted_rotation_mrad: np.ndarray
    predicted_translation_mm: np.ndarray
    reprojection_rms_px: np.ndarray | None = None
    outliers: dict = field(default_factory=dict)
    failed: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    @property
    def rms_rotation_mrad(self) -> float:
        return _rms(self.rotation_mrad)

    @property
    def rms_translation_mm(self) -> float:
        return _rms(self.translation_mm)

    @property
    def predicted_rms_rotation_mrad(self) -> float:
        return _rms(self.predicted_rotation_mrad)

    @property
    def predicted_rms_translation_mm(self) -> float:
        return _rms(self.predicted_translation_mm)

    @property
    def rms_reprojection_px(self) -> float | None:
        return None if self.reprojection_rms_px is None else _rms(self.reprojection_rms_px)

    def to_dict(self, station_names=None) -> dict:
        name = _namer(station_names)
        n = len(self.rotation_mrad)
        stations = []
        for i in range(n):
            entry = {
                "station": name(i),
                "rotation_mrad": float(self.rotation_mrad[i]),
                "translation_mm": float(self.translation_mm[i]),
                "predicted_rotation_mrad": float(self.predicted_rotation_mrad[i]),
                "predicted_translation_mm": float(self.predicted_translation_mm[i]),
            }
            if self.reprojection_rms_px is not None:
                entry["reprojection_rms_px"] = float(self.reprojection_rms_px[i])
            stations.append(entry)
        out = {
            "kind": self.kind,
            "folds": len(self.folds),
            "rms_rotation_mrad": self.rms_rotation_mrad,
            "rms_translation_mm": self.rms_translation_mm,
            "max_rotation_mrad": _max(self.rotation_mrad),
            "max_translation_mm": _max(self.translation_mm),
            "predicted_rms_rotation_mrad": self.predicted_rms_rotation_mrad,
            "predicted_rms_translation_mm": self.predicted_rms_translation_mm,
            "stations": stations,
            "outliers": {str(name(i)): reason for i, reason in self.outliers.items()},
            "warnings": list(self.warnings),
        }
        if self.reprojection_rms_px is not None:
            out["rms_reprojection_px"] = self.rms_reprojection_px
            out["max_reprojection_px"] = _max(self.reprojection_rms_px)
        if self.failed:
            out["failed_folds"] = {str(k): v for k, v in self.failed.items()}
        return out


def kfold_splits(n_stations: int, folds: int) -> list[tuple[list, list]]:
    """``(train, test)`` per fold; fold ``f`` holds out stations ``f, f + k, f + 2k, ...`` (spread over the run).

    ``folds == n_stations`` is leave-one-out. Raises when a fold would leave fewer than
    :data:`MIN_TRAIN` stations to solve on.
    """
    if folds < 2:
        raise BadInputError(f"k-fold cross-validation needs at least 2 folds, got {folds}")
    if folds > n_stations:
        raise BadInputError(f"{folds} folds of {n_stations} stations: at most one fold per station (leave-one-out)")
    largest = -(-n_stations // folds)
    if n_stations - largest < MIN_TRAIN:
        need = MIN_TRAIN + largest if folds < n_stations else MIN_TRAIN + 1
        raise BadInputError(
            f"{n_stations} stations are too few for {folds}-fold cross-validation: a fold holds out {largest} and "
            f"leaves {n_stations - largest} to solve on, and a solve needs {MIN_TRAIN}; record at least {need} "
            "stations or use fewer folds"
        )
    splits = []
    for f in range(folds):
        test = list(range(f, n_stations, folds))
        splits.append(([i for i in range(n_stations) if i not in test], test))
    return splits


def cross_validate(gripper2base, target2cam, setup: str = EYE_IN_HAND, method: str = "ml", sigma=None,
                   folds: int | None = None, detections=None, camera=None, station_names=None,
                   noise_model=None, pose_noise: PoseNoise | None = None) -> CrossValidation:
    """k-fold cross-validation (``folds``), or leave-one-out when ``folds`` is None.

    Each fold is calibrated on the other stations (``method``, no outlier rejection), and its
    stations' camera poses are predicted from their robot poses alone. A fold whose training
    stations cannot determine X leaves its stations' errors NaN and says why in ``failed``.
    ``station_names`` name the stations in the outlier reasons.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    n = len(g)
    k = n if folds is None else int(folds)
    if folds is None and n < MIN_TRAIN + 1:
        raise BadInputError(
            f"{n} stations are too few for leave-one-out: each solve needs {MIN_TRAIN} stations besides the one "
            f"predicted; record at least {MIN_TRAIN + 1}"
        )
    splits = kfold_splits(n, k)
    keys = ("rotation_mrad", "translation_mm", "predicted_rotation_mrad", "predicted_translation_mm")
    values = {key: np.full(n, np.nan) for key in keys}
    reprojection = np.full(n, np.nan) if detections is not None and camera is not None else None
    failed = {}
    pose_noise = _pose_noise(detections, camera, pose_noise)
    for f, (train, test) in enumerate(splits):
        try:
            fit = _fit(g, c, train, setup, method, sigma, pose_noise, noise_model)
        except HecalError as exc:
            failed[f] = str(exc)
            continue
        e = _errors(g, c, fit, train, test, setup, detections, camera)
        for key in keys:
            values[key][test] = e[key]
        if reprojection is not None:
            reprojection[test] = e["reprojection_rms_px"]
    kind = "leave-one-out" if k == n else "k-fold"
    outliers = {}
    if kind == "leave-one-out":  # k-fold errors within a fold share one calibration's error
        outliers = prediction_outliers(values["rotation_mrad"], values["translation_mm"],
                                       values["predicted_rotation_mrad"], values["predicted_translation_mm"],
                                       station_names)
    warning = far_above_warning(_rms(values["rotation_mrad"]), _rms(values["translation_mm"]),
                                _rms(values["predicted_rotation_mrad"]), _rms(values["predicted_translation_mm"]),
                                f"stations ({kind} cross-validation)")
    return CrossValidation(
        kind, [test for _, test in splits], values["rotation_mrad"], values["translation_mm"],
        values["predicted_rotation_mrad"], values["predicted_translation_mm"], reprojection, outliers, failed,
        [warning] if warning else [],
    )


def prediction_outliers(rotation_mrad, translation_mm, predicted_rotation_mrad, predicted_translation_mm,
                        station_names=None) -> dict:
    """Stations whose held-out prediction error is an outlier: station index -> reason.

    Each error is normalised by the station's own predicted RMS error (a station far from the
    others, or with a long lever arm, is expected to be predicted worse). A station is an outlier
    when its normalised error, in rotation or in translation, exceeds :data:`OUTLIER_RATIO` times
    the median of the other stations' and :data:`OUTLIER_MIN_Z` times its own prediction. At most
    a minority is named, worst first. Under the noise model a station passes both by chance with
    probability below 1e-5.
    """
    rot = np.asarray(rotation_mrad, dtype=float)
    trans = np.asarray(translation_mm, dtype=float)
    z_rot = rot / np.maximum(np.asarray(predicted_rotation_mrad, dtype=float), _FLOOR_MRAD)
    z_trans = trans / np.maximum(np.asarray(predicted_translation_mm, dtype=float), _FLOOR_MM)
    ok = np.isfinite(z_rot) & np.isfinite(z_trans)
    n = len(rot)
    if ok.sum() < MIN_TRAIN:
        return {}
    name = _namer(station_names)
    ratio = np.zeros(n)
    for i in np.flatnonzero(ok):
        others = ok.copy()
        others[i] = False
        ratio[i] = max(z_rot[i] / max(np.median(z_rot[others]), 1e-12),
                       z_trans[i] / max(np.median(z_trans[others]), 1e-12))
    candidates = [int(i) for i in np.argsort(-ratio)
                  if ok[i] and ratio[i] > OUTLIER_RATIO and max(z_rot[i], z_trans[i]) > OUTLIER_MIN_Z]
    outliers = {}
    for i in candidates[: (int(ok.sum()) - 1) // 2]:
        others = ok.copy()
        others[i] = False
        outliers[i] = (
            f"station {name(i)}: held out, its camera pose is predicted {rot[i]:.2f} mrad / {trans[i]:.2f} mm off, "
            f"{max(z_rot[i], z_trans[i]):.1f}x its predicted error ({predicted_rotation_mrad[i]:.2f} mrad / "
            f"{predicted_translation_mm[i]:.2f} mm) and {ratio[i]:.1f}x the other stations' (median "
            f"{np.median(rot[others]):.2f} mrad / {np.median(trans[others]):.2f} mm): pose read before the arm "
            "settled, a wrong target detection, or the target bumped?"
        )
    return outliers


# ------------------------------------------------------------------------- everything


@dataclass
class Verification:
    """The whole verification of a station set (:func:`verify`).

    Attributes:
        setup, method: as solved; station_names: names of the stations verified (in order).
        holdout: the main hold-out split (None if it could not be made: see ``skipped``).
        against_n: the rows of the table against N; k_fold, leave_one_out: cross-validations.
        uncertainty: the result's 1 sigma per axis and its bootstrap check.
        rejected: stations left out before verifying (name -> reason), from the solve.
        skipped: part -> the message saying why it was not computed (too few stations, ...).
        warnings: everything the user should read.
        noise_model: the noise model every training set was solved under (the answer's chosen
            one, :func:`hecal.calibration.noise_choice.candidates`), None when each solve chose
            its own or took ``sigma``.
    """

    setup: str
    method: str
    station_names: list
    holdout: HoldoutVerification | None = None
    against_n: list | None = None
    k_fold: CrossValidation | None = None
    leave_one_out: CrossValidation | None = None
    uncertainty: Uncertainty | None = None
    rejected: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    consistency: ConsistencyTest | None = None
    noise_model: str | None = None

    @property
    def outliers(self) -> dict:
        """Station index -> reason: from the consistency test where there is one (each station's
        own share of it), else from the leave-one-out cross-validation (empty without either)."""
        if self.consistency is not None:
            return self.consistency.outliers(self.station_names)
        return dict(self.leave_one_out.outliers) if self.leave_one_out is not None else {}

    def to_dict(self) -> dict:
        """JSON form: ``holdout``, ``against_n``, ``k_fold``, ``leave_one_out`` (each the part's dict or
        ``{"error": message}``), ``outliers``, ``uncertainty``, ``rejected``, ``warnings``."""
        names = self.station_names

        def part(name, value, convert):
            if value is not None:
                return convert(value)
            return {"error": self.skipped.get(name, "not computed")}

        return {
            "setup": self.setup,
            "method": self.method,
            "stations": list(names),
            "holdout": part("holdout", self.holdout, lambda h: h.to_dict(names)),
            "against_n": part("against_n", self.against_n, lambda rows: [r.to_dict() for r in rows]),
            "k_fold": part("k_fold", self.k_fold, lambda cv: cv.to_dict(names)),
            "leave_one_out": part("leave_one_out", self.leave_one_out, lambda cv: cv.to_dict(names)),
            "outliers": {str(names[i]): reason for i, reason in self.outliers.items()},
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_dict(),
            "consistency": None if self.consistency is None else self.consistency.to_dict(),
            "rejected": dict(self.rejected),
            "noise_model": self.noise_model,
            "warnings": list(self.warnings),
        }

    def result_entries(self) -> tuple[dict, dict | None]:
        """``(verification, uncertainty)`` for ``result.json``: the hold-out's keys at the top of
        ``verification`` (as :meth:`HoldoutVerification.to_dict`), the other parts beside them."""
        data = self.to_dict()
        holdout = data.pop("holdout")
        verification = {**holdout, **{k: data[k] for k in ("against_n", "k_fold", "leave_one_out", "outliers",
                                                           "consistency")}}
        verification["warnings"] = data["warnings"]
        return verification, data["uncertainty"]


def verify(gripper2base, target2cam, setup: str = EYE_IN_HAND, method: str = "ml", sigma=None, station_names=None,
           detections=None, camera=None, result: CalibrationResult | None = None, folds: int | None = DEFAULT_FOLDS,
           leave_one_out: bool = True, against_n: bool = True, bootstrap: int = BOOTSTRAP_RESAMPLES,
           seed: int = 0, pose_noise: PoseNoise | None = None) -> Verification:
    """Verify a station set: hold-out, table against N, k-fold and leave-one-out, uncertainty.

    Args:
        gripper2base, target2cam: ``(N, 4, 4)`` the stations to verify (m), e.g. those a solve used.
        setup, method, sigma: as :func:`hecal.calibrate`.
        station_names: N names for the output (default ``"0"``, ``"1"``, ...).
        detections, camera: per-station :class:`~hecal.vision.detect.Detection` and the intrinsics, for the
            held-out reprojection errors (image sessions).
        result: the calibration of all N stations whose uncertainty is reported (default: solved
            here with ``method``).
        folds: k of the k-fold cross-validation (None: none); leave_one_out, against_n: run them.
        bootstrap: resamples of the bootstrap check of the uncertainty (0: none); seed: its seed.
        pose_noise: the detections' :class:`PoseNoise` if the caller has it (else estimated from them once).

    Every training set is solved under the noise model ``result`` chose (its ``noise_choice``), so
    the checks test the model of the answer. A part that cannot run (too few stations, a degenerate
    subset) is skipped with its message in ``skipped``; the uncertainty needs a solvable station
    set and raises otherwise.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    n = len(g)
    names = [str(s) for s in station_names] if station_names is not None else [str(i) for i in range(n)]
    out = Verification(setup, method, names)
    sigma = NoiseModel.from_any(sigma)
    pose_noise = _pose_noise(detections, camera, pose_noise)
    if result is None:
        result = calibrate(g, c, setup=setup, method=method, sigma=sigma, reject_outliers=False, station_names=names,
                           pose_noise=pose_noise)
    # every training set is solved under the noise model the answer chose, not a choice of its own
    chosen = out.noise_model = result.noise_choice.chosen if result.noise_choice is not None else None

    failures = []

    def attempt(part, function):
        try:
            return function()
        except HecalError as exc:
            out.skipped[part] = str(exc)
            failures.append(f"{part.replace('_', ' ')}: {exc}")
            return None

    out.holdout = attempt("holdout", lambda: verify_holdout(g, c, setup, method, sigma, detections=detections,
                                                            camera=camera, noise_model=chosen, pose_noise=pose_noise))
    if against_n:
        out.against_n = attempt("against_n", lambda: table_against_n(g, c, setup, method, sigma, detections=detections,
                                                                     camera=camera, noise_model=chosen,
                                                                     pose_noise=pose_noise))
    else:
        out.skipped["against_n"] = "not asked for"
    if folds is None:
        out.skipped["k_fold"] = "not asked for"
    elif folds >= n:
        out.skipped["k_fold"] = f"{folds} folds of {n} stations is leave-one-out"
    else:
        out.k_fold = attempt("k_fold", lambda: cross_validate(g, c, setup, method, sigma, folds, detections, camera,
                                                              names, chosen, pose_noise))
    if leave_one_out:
        out.leave_one_out = attempt("leave_one_out", lambda: cross_validate(g, c, setup, method, sigma, None,
                                                                            detections, camera, names, chosen,
                                                                            pose_noise))
    else:
        out.skipped["leave_one_out"] = "not asked for"
    out.uncertainty = result_uncertainty(result, g, c, bootstrap, seed, sigma)
    out.consistency = consistency_test(result, out)
    # with the consistency test, the parts' own fixed-ratio warnings give way to it
    parts = (out.uncertainty,) if out.consistency is not None else (out.holdout, out.k_fold, out.leave_one_out,
                                                                      out.uncertainty)
    for part in parts:
        if part is not None:
            out.warnings.extend(w for w in part.warnings if w not in out.warnings)
    if out.consistency is not None and out.consistency.verdict != "pass":
        out.warnings.append(f"the camera poses predicted at the {out.consistency.line()} are worse than the error "
                            f"model allows (a chance of {out.consistency.p_value:.1g} with errors "
                            f"{TOLERANCE:g}x the prediction): the target or camera moved between stations, poses read "
                            "before the arm settled or in another frame (a TCP instead of the flange), or wrong "
                            "intrinsics")
    out.warnings.extend(reason for reason in out.outliers.values())
    out.warnings.extend(failures)
    return out


def consistency_test(result: CalibrationResult, verification: Verification) -> ConsistencyTest | None:
    """The consistency test (:mod:`hecal.calibration.consistency`) of the held-out prediction made
    with the answer's own model: the arm error's cross-validation folds where the answer corrects
    the arm's kinematic error (every station predicted from its corrected flange pose, with the
    covariance that correction leaves), else the k-fold (or leave-one-out) cross-validation of the
    pose solve. None when neither ran."""
    fit = getattr(result, "arm_error", None)
    held = None if fit is None or not fit.used else fit.held_out
    if held is not None and held.covariance is not None:
        return discrepancy_test(held.discrepancy, held.covariance,
                                f"{len(held.folds)}-fold, solved with the arm error as the answer")
    for cv in (verification.k_fold, verification.leave_one_out):
        if cv is not None:
            return error_size_test(cv.rotation_mrad, cv.translation_mm, cv.predicted_rotation_mrad,
                                   cv.predicted_translation_mm, cv.kind)
    return None


def verify_pose_pairs(pairs, setup: str = EYE_IN_HAND, method: str = "ml", sigma=None, detections=None, camera=None,
                      reject_outliers: bool = True, **options) -> Verification:
    """Solve ``pairs`` (:class:`hecal.calibration.posefiles.PosePairs`) as ``hecal solve`` does, then
    :func:`verify` its stations.

    The stations the solve rejects (screw invariants, loop outliers) are named in
    ``Verification.rejected`` and left out of the verification. With ``detections`` (one per
    station of ``pairs``) and ``camera``, the result is refined on pixels before its uncertainty is
    reported, and the held-out reprojection errors are added. ``options`` go to :func:`verify`.
    """
    names = [str(s) for s in pairs.station_names]
    pose_noise = _pose_noise(detections, camera)
    result = calibrate(pairs.gripper2base, pairs.target2cam, setup=setup, method=method, sigma=sigma,
                       reject_outliers=reject_outliers, station_names=names, pose_noise=pose_noise)
    used = list(result.stations_used)
    g, c = pairs.gripper2base[used], pairs.target2cam[used]
    used_detections = None if detections is None else [detections[i] for i in used]
    if used_detections is not None and camera is not None:
        from hecal.calibration.pixels import refine_result_on_pixels

        result, _ = refine_result_on_pixels(result, g, used_detections, camera, c, pose_noise=pose_noise.subset(used))
    out = verify(g, c, setup, method, sigma, [names[i] for i in used], used_detections, camera, result,
                 pose_noise=None if pose_noise is None else pose_noise.subset(used), **options)
    out.rejected = {names[i]: reason for i, reason in result.stations_rejected.items()}
    out.warnings = [w for w in result.warnings if w not in out.warnings] + out.warnings
    return out


