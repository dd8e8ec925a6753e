"""Do the camera and the robot measure lengths alike? The scale between their translations.

A focal length that is off, a target whose squares are not the size its spec says, or robot poses
in another unit scale every distance the camera measures against the robot's: the target's pose
``target2cam`` comes out with its translation ``s`` times too long (a focal length 1 % too long puts
the board 1 % too far; squares printed 2 % smaller than specified, 2 % too far). The loop
``M_i X C_i = Y`` (conventions.md) then closes only with the wrong X, and the robot noise that the
solve estimates soaks it up, so the answer looks merely noisy.

:func:`estimate_scale` solves the loop with one more unknown, ``C_i(s) = [R_C, s t_C]``, together
with X and Y, each station's discrepancy whitened by its covariance as the maximum-likelihood solve
weights it (:func:`hecal.calibration.solvers.ml.weighting`), and gives ``s`` with its standard
error from the Jacobian. A robot moves the camera by known distances, so ``s`` is observable
wherever the stations differ in rotation (Tsai & Lenz 1989, eq. 11's translation part: each motion
gives ``(R_A - I) t_X = R_X t_B - t_A``, linear in ``s t_B``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from hecal.calibration.solvers.ml import loop_discrepancy, noise_jacobians, refine_ml, weighting
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import perturbed

#: A scale this many standard errors from 1 is not noise ...
SCALE_Z = 4.0
#: ... and it matters from this fraction on (0.2 %: 0.8 mm at 0.4 m).
SCALE_MIN_RELATIVE = 0.002


@dataclass
class ScaleCheck:
    """``scale`` (camera translations over the robot's) with its standard error ``std``."""

    scale: float
    std: float

    @property
    def off(self) -> bool:
        """Whether the scale is beyond noise (:data:`SCALE_Z`) and beyond :data:`SCALE_MIN_RELATIVE`."""
        deviation = abs(self.scale - 1.0)
        return deviation > SCALE_Z * self.std and deviation > SCALE_MIN_RELATIVE

    def line(self) -> str:
        """One line: the scale and, when it is off, which inputs would make it and by how much."""
        text = f"scale camera/robot {self.scale:.5f} +- {self.std:.5f}"
        if not self.off:
            return text + ": the camera and the robot measure lengths alike"
        percent = (self.scale - 1.0) * 100
        longer = "longer" if percent > 0 else "shorter"
        unit = abs(np.log10(abs(self.scale))) > 2.5  # a factor of about 1000: mm against m
        if unit:
            return (text + f": the camera's distances are {self.scale:.4g} times the robot's: the robot poses or the "
                    "target's size are in another unit (mm against m)")
        return (text + f": the camera's distances are {abs(percent):.1f} % {longer} than the robot's: the focal "
                f"length is about {abs(percent):.1f} % too {'long' if percent > 0 else 'short'} (check --intrinsics), "
                f"or the target's squares are {abs(percent):.1f} % {'larger' if percent > 0 else 'smaller'} in its "
                "spec than printed (measure them)")

    def to_dict(self) -> dict:
        return {"scale": self.scale, "std": self.std, "off": self.off, "line": self.line()}


def estimate_scale(gripper2base, target2cam, setup: str, x, y, noise: NoiseModel,
                   camera_covariance=None) -> ScaleCheck:
    """``s`` and its standard error, from the stations ``gripper2base``, ``target2cam`` ``(N, 4, 4)``
    (m), starting at the answer ``x``, ``y`` ``(4, 4)``; each station weighted by ``noise``'s
    robot part and its measured ``camera_covariance`` ``(N, 6, 6)`` (else ``noise``'s camera part),
    then again with the noise the ML solve estimates on the stations rescaled by that first ``s``.

    The standard error is scaled by the whitened residual's RMS where that exceeds 1 (a noise model
    too optimistic for these stations widens it, never narrows it).
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)

    def scaled(log_scale):
        out = c.copy()
        out[:, :3, 3] *= np.exp(log_scale)
        return out

    def solve(noise, start):
        j_r, j_c = noise_jacobians(g, scaled(start[12]), perturbed(x, start[:6]), perturbed(y, start[6:12]), setup)
        whitener = weighting(j_r, j_c, noise.per_axis_variances(), camera_covariance)

        def residuals(v):
            e = loop_discrepancy(g, scaled(v[12]), perturbed(x, v[:6]), perturbed(y, v[6:12]), setup)
            return np.einsum("nij,nj->ni", whitener, e).ravel()

        return least_squares(residuals, start, method="lm", x_scale=np.full(13, 1e-3))

    fit = solve(noise, np.zeros(13))
    # a scale off makes the solve's noise estimate soak it up: estimated again on the rescaled
    # stations, the noise is the stations' own, and so is the scale's standard error
    rescaled = refine_ml(g, scaled(fit.x[12]), setup, perturbed(x, fit.x[:6]), camera_covariance=camera_covariance)
    fit = solve(rescaled.noise, fit.x)
    dof = max(len(fit.fun) - 13, 1)
    variance = max(float(fit.fun @ fit.fun) / dof, 1.0)
    covariance = np.linalg.pinv(fit.jac.T @ fit.jac) * variance
    # the fit scales the camera's translations onto the robot's: the camera's against the robot's is its inverse
    scale, std = float(np.exp(-fit.x[12])), float(np.sqrt(max(covariance[12, 12], 0.0)))
    return ScaleCheck(scale, scale * std)
