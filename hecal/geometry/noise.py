"""The measurement noise model of a cell.

Each sigma is, as in Tsai & Lenz (1989, Sec. III-A), the RMS of the *magnitude* of the 3-D error
vector, so each axis carries ``sigma / sqrt(3)``. Rotation noise perturbs a measured rotation as
``R_measured = R_true @ Exp(omega)`` (omega in the measured frame, rad); translation noise adds
``v`` (m) to the measured translation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hecal.errors import BadInputError


@dataclass(frozen=True)
class NoiseModel:
    """Noise of the robot flange pose and of the measured target pose.

    Attributes:
        robot_rotation_rad: RMS rotation error magnitude of ``gripper2base`` (rad).
        robot_translation_m: RMS translation error magnitude of ``gripper2base`` (m).
        camera_rotation_rad: RMS rotation error magnitude of ``target2cam`` (rad).
        camera_translation_m: RMS translation error magnitude of ``target2cam`` (m).
    """

    robot_rotation_rad: float
    robot_translation_m: float
    camera_rotation_rad: float
    camera_translation_m: float

    def __post_init__(self):
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value < 0:
                raise BadInputError(f"noise {name} = {value} must be a finite number >= 0")

    def per_axis_variances(self) -> np.ndarray:
        """Per-axis variances ``(4,)``: robot rot, robot trans, camera rot, camera trans."""
        values = np.array(
            [
                self.robot_rotation_rad,
                self.robot_translation_m,
                self.camera_rotation_rad,
                self.camera_translation_m,
            ]
        )
        return values**2 / 3.0

    @classmethod
    def from_per_axis_variances(cls, variances) -> NoiseModel:
        """Inverse of :meth:`per_axis_variances` (4 values, same order)."""
        return cls(*(float(v) for v in np.sqrt(3.0 * np.asarray(variances, dtype=float))))

    def scaled(self, factor: float) -> NoiseModel:
        """This noise model with every sigma multiplied by ``factor``."""
        return NoiseModel(*(factor * v for v in asdict(self).values()))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_any(cls, sigma) -> NoiseModel | None:
        """Accept a NoiseModel, a dict with its field names, a 4-sequence, or None."""
        if sigma is None or isinstance(sigma, cls):
            return sigma
        if isinstance(sigma, dict):
            try:
                return cls(**sigma)
            except TypeError as exc:
                raise BadInputError(f"noise model: {exc}; expected {list(cls.__annotations__)}") from None
        values = list(np.asarray(sigma, dtype=float).ravel())
        if len(values) != 4:
            raise BadInputError(
                "sigma needs 4 values: robot rotation (rad), robot translation (m), "
                "camera rotation (rad), camera translation (m)"
            )
        return cls(*values)


#: Tsai & Lenz's simulation noise (Sec. IV-A): sigma_R = 1.5 mrad, sigma_Tg = 5 mil, sigma_Tc = 3 mil.
TSAI_LENZ_NOISE = NoiseModel(
    robot_rotation_rad=1.5e-3,
    robot_translation_m=5 * 25.4e-6,
    camera_rotation_rad=1.5e-3,
    camera_translation_m=3 * 25.4e-6,
)
