"""The motion caps a user sets for a cell (SI units), enforced by every arm driver and by plan export."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hecal.errors import BadInputError


@dataclass(frozen=True)
class Limits:
    """Motion limits every arm enforces (SI units): the caps a user sets, not the robot's own."""

    max_speed_m_s: float = 0.25
    max_accel_m_s2: float = 0.5
    max_angular_speed_rad_s: float = 0.5

    def check(self, speed: float, accel: float) -> None:
        for name, value, cap in (("speed", speed, self.max_speed_m_s), ("acceleration", accel, self.max_accel_m_s2)):
            if not np.isfinite(value) or value <= 0:
                raise BadInputError(f"{name} {value!r} must be a positive number")
            if value > cap + 1e-12:
                raise BadInputError(f"{name} {value:g} is above the cap {cap:g}: lower it or raise the cap knowingly")
