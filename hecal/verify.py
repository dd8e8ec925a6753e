"""Verification by predicting held-out camera poses (Tsai & Lenz 1989, Sec. IV-B).

Residuals on the stations a solver used can be small while the answer is wrong. So: calibrate on
a subset of the stations, take the far side of the loop (``target2base`` for eye-in-hand,
``target2gripper`` for eye-to-hand) as the rotation-averaged estimate over that subset, predict the
camera pose at every held-out station from its robot pose alone,

    target2cam_predicted_k = inv(X) @ inv(M_k) @ Y,

and compare with the measured one. The errors (mrad, mm) are what the calibration will do on new
robot poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hecal.calibrate import calibrate
from hecal.errors import BadInputError
from hecal.motions import robot_side
from hecal.se3 import invert, transform_distance

#: Fewest stations to solve on for a hold-out check (3 solve; a fourth keeps the verdict robust).
MIN_TRAIN = 4


@dataclass
class HoldoutVerification:
    """Prediction errors at held-out stations.

    Attributes:
        train / test: station indices solved on and predicted.
        rotation_mrad / translation_mm: ``(len(test),)`` errors of the predicted camera poses.
        method: the solver used on the training stations.
    """

    train: list
    test: list
    rotation_mrad: np.ndarray
    translation_mm: np.ndarray
    method: str

    @property
    def rms_rotation_mrad(self) -> float:
        return float(np.sqrt(np.mean(self.rotation_mrad**2)))

    @property
    def rms_translation_mm(self) -> float:
        return float(np.sqrt(np.mean(self.translation_mm**2)))

    def to_dict(self, station_names=None) -> dict:
        name = (lambda i: station_names[i]) if station_names is not None else (lambda i: int(i))
        return {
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


def verify_holdout(gripper2base, target2cam, setup: str = "eye-in-hand", method: str = "ml", sigma=None,
                   train=None, test=None) -> HoldoutVerification:
    """Calibrate on ``train`` and predict the camera poses at ``test`` (default: :func:`holdout_split`)."""
    gripper2base = np.asarray(gripper2base, dtype=float)
    target2cam = np.asarray(target2cam, dtype=float)
    if train is None or test is None:
        train, test = holdout_split(len(gripper2base))
    result = calibrate(gripper2base[train], target2cam[train], setup=setup, method=method, sigma=sigma,
                       reject_outliers=False)
    robot = robot_side(gripper2base[test], setup)
    predicted = invert(result.transform)[None] @ invert(robot) @ result.fixed
    rot, trans = transform_distance(predicted, target2cam[test])
    return HoldoutVerification(list(train), list(test), rot * 1e3, trans * 1e3, method)
