"""Does the held-out prediction agree with its own error model? A chi-square test with a stated
false-alarm rate, in place of a fixed "far worse than predicted" ratio.

Every station is predicted once by a solve that did not see it (k-fold), with the model the answer
was solved with. Under that model the loop discrepancy ``e_k`` (6,) of station ``k``'s prediction
is zero-mean with covariance ``Sigma_k`` (its own noise plus the training solve's uncertainty
carried to it: :func:`hecal.calibration.arm_error.predicted_covariance`,
:func:`hecal.calibration.uncertainty.discrepancy_covariance`), so

    T = sum_k e_k^T Sigma_k^-1 e_k  ~  chi-square(6 M)

for M stations (Tsai & Lenz 1989, Sec. IV-B, verify on stations not solved on; the test statistic
is the Mahalanobis form of their RMS comparison). Where only the predicted RMS of the rotation
angle and of the translation distance are known, each is taken as an isotropic 3-vector:
``T = sum_k 3 (e_rot,k / p_rot,k)^2 + 3 (e_trans,k / p_trans,k)^2``.

An error model is never exact: on the simulated cells, whose noise hecal's model describes, the
held-out errors of consistent runs come out up to about 1.5 to 2 times the predicted RMS (``T / dof``
of 1.3 to 4: the detector's per-view error exceeds the covariance PnP gives it). So the test allows
the model a :data:`TOLERANCE` in RMS and refuses consistency when
``P(chi-square(dof) > T / TOLERANCE^2) < ALPHA``: a false alarm in at most 1 % of runs whose errors
are within that factor of the prediction, while the faults a user cares about (a board bumped by
1 mm, a TCP reported for the flange, a camera slipping on its bracket) give errors 5 to 100 times
the prediction. ``benchmarks/verification_roc.py`` measures the rates the simulated cells give.
``T / dof`` near 1 says the model's figures can be believed as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import gammaincc

#: How far (a factor on the RMS) the held-out errors may exceed the model's prediction before the
#: test counts them against it (see the module docstring).
TOLERANCE = 2.0
#: A station is named when its own share of ``T`` is this many times the median of the others' ...
OUTLIER_SHARE_RATIO = 16.0
#: The false-alarm rate the test is set for: CHECK below this p-value ...
ALPHA = 0.01
#: ... and FAIL below this one (the discrepancy is then many times what noise can make).
FAIL_ALPHA = 1e-6


@dataclass
class ConsistencyTest:
    """The held-out prediction against its error model (module docstring).

    Attributes:
        statistic: ``T``; dof: its degrees of freedom (6 per station); p_value: ``P(chi2(dof) >
            T / TOLERANCE^2)``.
        source: which prediction was tested (``"arm error folds"``, ``"k-fold"``).
        per_station: ``(M,)`` each station's share of ``T`` (mean ``6`` under the model).
    """

    statistic: float
    dof: int
    p_value: float
    source: str
    per_station: np.ndarray
    #: RMS over the stations of the measured and the predicted error (mrad, mm) where known.
    rms_rotation_mrad: float | None = None
    rms_translation_mm: float | None = None
    predicted_rms_rotation_mrad: float | None = None
    predicted_rms_translation_mm: float | None = None
    #: The station indices ``per_station`` holds (those with finite figures).
    kept: np.ndarray | None = None

    def outliers(self, station_names=None) -> dict:
        """Station index -> one line, for the stations whose own share ``t_k`` of ``T`` is beyond chance
        once the number of stations is allowed for (``P(chi2(6) > t_k / TOLERANCE^2) < ALPHA / M``) and
        :data:`OUTLIER_SHARE_RATIO` times the median of the others' (a minority, worst first)."""
        m = len(self.per_station)
        if m < 4:
            return {}
        tail = chi2_sf(self.per_station / TOLERANCE**2, 6)
        others = np.array([np.median(np.delete(self.per_station, k)) for k in range(m)])
        share = self.per_station / np.maximum(others, 1e-300)
        worst = [int(k) for k in np.argsort(tail) if tail[k] < ALPHA / m and share[k] > OUTLIER_SHARE_RATIO]
        kept = np.arange(m) if self.kept is None else self.kept
        name = (lambda k: station_names[k]) if station_names is not None else (lambda k: k)
        return {int(kept[k]): (f"station {name(kept[k])}: held out, its camera pose is "
                               f"{np.sqrt(self.per_station[k] / 6):.1f}x as far off as its own error model predicts "
                               f"({np.sqrt(share[k]):.1f}x the others'): a pose read before the arm settled, a wrong "
                               "detection, or the target or camera moved at that station") for k in worst}

    @property
    def ratio(self) -> float:
        """``T / dof``: about 1 when the held-out errors are as large as the model predicts."""
        return self.statistic / max(self.dof, 1)

    @property
    def verdict(self) -> str:
        """``pass``, ``check`` (p below :data:`ALPHA`) or ``fail`` (p below :data:`FAIL_ALPHA`)."""
        if self.p_value < FAIL_ALPHA:
            return "fail"
        return "check" if self.p_value < ALPHA else "pass"

    def to_dict(self) -> dict:
        return {"statistic": self.statistic, "dof": self.dof, "p_value": self.p_value, "ratio": self.ratio,
                "alpha": ALPHA, "fail_alpha": FAIL_ALPHA, "tolerance": TOLERANCE, "source": self.source,
                "verdict": self.verdict,
                "rms_rotation_mrad": self.rms_rotation_mrad, "rms_translation_mm": self.rms_translation_mm,
                "predicted_rms_rotation_mrad": self.predicted_rms_rotation_mrad,
                "predicted_rms_translation_mm": self.predicted_rms_translation_mm,
                "per_station": self.per_station.tolist()}

    def line(self) -> str:
        """One line: the held-out figures beside their prediction and the test's result."""
        figures = ""
        if self.rms_rotation_mrad is not None:
            figures = (f"{self.rms_rotation_mrad:.3g} mrad, {self.rms_translation_mm:.3g} mm RMS against "
                       f"{self.predicted_rms_rotation_mrad:.3g} mrad, {self.predicted_rms_translation_mm:.3g} mm "
                       "predicted; ")
        return (f"held-out stations ({self.source}): {figures}chi-square {self.statistic:.0f} on {self.dof} "
                f"(ratio {self.ratio:.2f}, p = {self.p_value:.2g})")


def chi2_sf(statistic, dof):
    """``P(chi-square(dof) > statistic)``, the regularised upper incomplete gamma function
    ``Q(dof / 2, statistic / 2)`` (scipy.special, which the solvers load anyway: scipy.stats would add
    0.4 s to every start)."""
    return gammaincc(dof / 2.0, np.asarray(statistic, dtype=float) / 2.0)


def _p_value(statistic: float, dof: int) -> float:
    """``P(chi-square(dof) > statistic / TOLERANCE^2)``: the chance of a ``T`` this large when the
    held-out errors are :data:`TOLERANCE` times the prediction."""
    return float(chi2_sf(statistic / TOLERANCE**2, dof))


def _rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def discrepancy_test(discrepancy, covariance, source: str) -> ConsistencyTest:
    """The test on loop discrepancies ``discrepancy`` ``(M, 6)`` with their predicted covariances
    ``covariance`` ``(M, 6, 6)`` (rotation rad, translation m); stations with a non-finite one are
    left out."""
    e = np.asarray(discrepancy, dtype=float)
    cov = np.asarray(covariance, dtype=float)
    ok = np.all(np.isfinite(e), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
    e, cov = e[ok], cov[ok]
    z2 = np.einsum("ni,ni->n", e, np.linalg.solve(cov, e[..., None])[..., 0])
    dof = 6 * len(z2)
    statistic = float(z2.sum())
    predicted = np.trace(cov[:, :3, :3], axis1=1, axis2=2), np.trace(cov[:, 3:, 3:], axis1=1, axis2=2)
    return ConsistencyTest(statistic, dof, _p_value(statistic, dof), source, z2,
                           _rms(np.linalg.norm(e[:, :3], axis=1)) * 1e3, _rms(np.linalg.norm(e[:, 3:], axis=1)) * 1e3,
                           float(np.sqrt(predicted[0].mean())) * 1e3, float(np.sqrt(predicted[1].mean())) * 1e3,
                           np.flatnonzero(ok))


def error_size_test(rotation_mrad, translation_mm, predicted_rotation_mrad, predicted_translation_mm,
                    source: str) -> ConsistencyTest:
    """The test on error sizes alone: ``(M,)`` measured rotation angles (mrad) and translation
    distances (mm) against their predicted RMS; stations with a non-finite figure are left out."""
    values = [np.asarray(v, dtype=float) for v in (rotation_mrad, translation_mm, predicted_rotation_mrad,
                                                     predicted_translation_mm)]
    ok = np.all([np.isfinite(v) for v in values], axis=0)
    rot, trans, p_rot, p_trans = (v[ok] for v in values)
    z2 = 3 * (rot / np.maximum(p_rot, 1e-12)) ** 2 + 3 * (trans / np.maximum(p_trans, 1e-12)) ** 2
    dof = 6 * len(z2)
    statistic = float(z2.sum())
    return ConsistencyTest(statistic, dof, _p_value(statistic, dof), source, z2, _rms(rot), _rms(trans),
                           _rms(p_rot), _rms(p_trans), np.flatnonzero(ok))
