"""Is a stored calibration still valid? The revisit test of ``hecal check``.

A stored result gives X and the far side Y (``cam2gripper`` and ``target2base`` eye-in-hand,
``cam2base`` and ``target2gripper`` eye-to-hand). At station ``k`` of the session that made it, the
recorded flange pose ``G_k`` and camera pose ``C_k`` leave the loop discrepancy
``e_k = e(G_k, C_k; X, Y)`` of :func:`hecal.calibration.solvers.ml.loop_discrepancy` (rotation rad,
translation m): what the stored model does not explain at that station, the arm's kinematic error
at those joints (repeatable) plus that visit's noise. The same commanded pose visited again (the
same joints) gives ``e'_k``. If nothing moved, the difference

    d_k = e'_k - e_k                                                        (6,)

is the two visits' noise alone, zero-mean with covariance

    Sigma_k = Sigma'_k + Sigma^0_k,   Sigma = J_r S_r J_r^T + J_c S_c J_c^T

(:func:`hecal.calibration.uncertainty.discrepancy_covariance`: the stored robot noise ``S_r`` and
each frame's measured PnP covariance ``S_c``, mapped through the station's noise Jacobians). The
stored X/Y covariance enters both visits through the same parameter Jacobian ``J_p,k`` and cancels
to first order, and so does the arm's kinematic error: the revisit tests what changed, which the
stored uncertainty of X does not limit. The statistic is that of
:mod:`hecal.calibration.consistency` (Tsai & Lenz 1989, Sec. IV-B: verify by predicting camera poses
at stations, in its Mahalanobis form):

    T = sum_k d_k^T Sigma_k^-1 d_k  ~  chi-square(6 K),

FAIL when ``P(chi-square(6K) > T / TOLERANCE^2) < ALPHA``: at most :data:`ALPHA` false alarms
when the noise is within :data:`~hecal.calibration.consistency.TOLERANCE` (RMS) of its model.

What moved. A change ``delta`` of X (the camera on the flange: ``R_X Exp(w)``, ``t_X + v``) moves every
``d_k`` by ``J_X,k delta`` and a change of Y (the board in the base) by ``J_Y,k delta``, the two
halves of :func:`~hecal.calibration.solvers.ml.parameter_jacobian`. Each is fitted by weighted least
squares; the one whose fit leaves a chi-square (``6K - 6`` dof) that passes the same test names the
part, with the size of its change, if it beats the other by :data:`ATTRIBUTION_MARGIN` (scaled by
``TOLERANCE^2``); when neither fits, no single rigid motion of the camera or the board explains
the differences: the arm itself changed (a joint, a link, its base), or more than one part moved.

The robot noise ``S_r`` of a revisit is the arm's repeatability, not its absolute accuracy: the
stored noise model's robot part where the solve corrected the arm's kinematic error, else that
capped at :data:`ARM_REPEATABILITY` (:func:`revisit_noise`).

Whether K stations can tell the two apart is a property of their geometry alone: a camera change
``u`` (mrad and mm) leaves the board's best fit a residual ``u^T S_X u`` with ``S_X = A^T (I - P_B) A``
(``A``, ``B`` the whitened, stacked ``J_X``, ``J_Y``), and vice versa. The smallest change in the
worst direction that clears the margin, ``sqrt(margin TOLERANCE^2 / lambda_min)``, is reported
(:func:`separation`); stations are chosen to make it small (:func:`choose_stations`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from hecal.calibration.consistency import ALPHA, TOLERANCE, chi2_sf
from hecal.calibration.solvers.ml import loop_discrepancy, parameter_jacobian
from hecal.calibration.uncertainty import discrepancy_covariance
from hecal.errors import BadInputError
from hecal.geometry.motions import EYE_IN_HAND, robot_side
from hecal.geometry.noise import NoiseModel
from hecal.geometry.se3 import invert

PASS, FAIL = "PASS", "FAIL"
#: How much better (chi-square, before the TOLERANCE^2 scaling) one part's fit must be than the
#: other's to name it: a likelihood ratio of about exp(9 / 2) = 90 to 1.
ATTRIBUTION_MARGIN = 9.0
#: Stations that cannot attribute a change of this size (mrad and mm, the norm of the 6-vector) in
#: their worst direction cannot tell a camera move from a board move.
SEPARABLE_LIMIT = 1.0
#: Above this many subsets the stations are chosen greedily instead of by trying every subset.
MAX_SUBSETS = 5000
#: The most a UR-class arm's pose varies from one visit of a pose to the next (RMS rotation rad,
#: translation m): its ISO 9283 repeatability of 0.03 mm (UR3e, UR5e) to 0.05 mm (UR10e, UR16e) is a
#: mean plus three standard deviations, so an RMS of 0.05 mm holds a margin of about three, and
#: 0.1 mrad is that over the wrist's 0.3 m lever. It caps the stored robot noise of an arm, which
#: also holds what the revisit cancels (the arm's kinematic error, where the solve did not model it).
ARM_REPEATABILITY = (1e-4, 5e-5)
#: The parameters in mrad and mm: one unit of the scaled change is 1 mrad or 1 mm.
_SCALE = 1e-3


def parts(setup: str) -> dict:
    """What X and Y are for ``setup``: ``{"camera": ..., "board": ...}`` as a sentence's subject."""
    if setup == EYE_IN_HAND:
        return {"camera": "the camera moved on the flange (X changed)",
                "board": "the board moved in the base (the far side changed)"}
    return {"camera": "the camera moved in the base (X changed)",
            "board": "the board moved on the flange (the far side changed)"}


def _whitened(covariance: np.ndarray) -> np.ndarray:
    """``(K, 6, 6)`` ``L_k^-1`` with ``L_k L_k^T = Sigma_k``."""
    return np.linalg.inv(np.linalg.cholesky(covariance))


def _stack(whitener: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """``(6K, n)`` the whitened Jacobians of the stations, one on top of the other."""
    return (whitener @ jacobian).reshape(-1, jacobian.shape[-1])


def _orthogonal_information(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^T (I - P_B) A``: what of ``A``'s signal ``B`` cannot fit (both ``(6K, 6)``)."""
    q, _ = np.linalg.qr(b)
    residual = a - q @ (q.T @ a)
    return residual.T @ residual


def separation(jacobian: np.ndarray, covariance: np.ndarray) -> float:
    """The smallest change (the norm of its 6-vector in mrad and mm) of the camera or of the board, in
    its worst direction, that these stations attribute to the right part (module docstring); ``inf``
    when they cannot tell the two apart at all.

    ``jacobian`` ``(K, 6, 12)`` d e / d (X, Y) of the stations, ``covariance`` ``(K, 6, 6)`` of ``d``.
    """
    w = _whitened(covariance)
    a = _stack(w, jacobian[..., :6]) * _SCALE
    b = _stack(w, jacobian[..., 6:]) * _SCALE
    if a.shape[0] <= 6:
        return math.inf
    smallest = min(np.linalg.eigvalsh(_orthogonal_information(a, b))[0],
                   np.linalg.eigvalsh(_orthogonal_information(b, a))[0])
    if smallest <= 1e-12:
        return math.inf
    return float(math.sqrt(ATTRIBUTION_MARGIN * TOLERANCE**2 / smallest))


def revisit_noise(stored: NoiseModel, arm: bool = True) -> tuple[NoiseModel, str]:
    """The robot noise of one revisit, and where it came from: the stored noise model's robot part,
    for an arm capped at :data:`ARM_REPEATABILITY` (a pan-tilt unit's own repeatability is kept); the
    camera's is each frame's own (the model's camera part is not used)."""
    rotation, translation = stored.robot_rotation_rad, stored.robot_translation_m
    source = "the stored robot noise"
    if arm and (rotation > ARM_REPEATABILITY[0] or translation > ARM_REPEATABILITY[1]):
        rotation, translation = min(rotation, ARM_REPEATABILITY[0]), min(translation, ARM_REPEATABILITY[1])
        source = ("the stored robot noise capped at an arm's repeatability (the rest is its kinematic error, which "
                  "the same joints repeat)")
    return NoiseModel(rotation, translation, 0.0, 0.0), source


def revisit_covariance(gripper2base, target2cam, x, y, setup: str, noise: NoiseModel, camera_covariance):
    """``(K, 6, 6)`` covariance of one visit's loop discrepancy: the stored robot noise and each
    frame's measured camera covariance ``(K, 6, 6)`` (the noise model's camera part unused)."""
    return discrepancy_covariance(gripper2base, target2cam, x, y, setup, noise, None, camera_covariance)


@dataclass
class PartFit:
    """One part's change fitted to the differences (:func:`drift_test`).

    Attributes:
        part: ``camera`` (X) or ``board`` (Y); change: ``(6,)`` rotation (rad, about the part's own
            axes) and translation (m, in its parent's frame); statistic / dof / p_value: the
            chi-square left after the fit and its p-value (scaled by TOLERANCE^2, as the test).
    """

    part: str
    change: np.ndarray
    statistic: float
    dof: int
    p_value: float

    @property
    def rotation_mrad(self) -> float:
        return float(np.linalg.norm(self.change[:3]) * 1e3)

    @property
    def translation_mm(self) -> float:
        return float(np.linalg.norm(self.change[3:]) * 1e3)

    def to_dict(self) -> dict:
        return {"part": self.part, "rotation_mrad": self.rotation_mrad, "translation_mm": self.translation_mm,
                "change_rad_m": self.change.tolist(), "statistic": self.statistic, "dof": self.dof,
                "p_value": self.p_value}


@dataclass
class DriftTest:
    """The revisit test (module docstring).

    Attributes:
        stations: the revisited stations' names; differences: ``(K, 6)`` ``d_k`` (rad, m);
            covariance: ``(K, 6, 6)`` its model; statistic / dof / p_value: the chi-square test.
        rotation_mrad / translation_mm: ``(K,)`` the size of each ``d_k``; allowed_rotation_mrad /
            allowed_translation_mm: ``(K,)`` ``TOLERANCE`` times its predicted RMS.
        fits: the camera's and the board's fitted change; moved: ``camera``, ``board``, ``arm``
            (neither fits), ``camera or board`` (both fit alike) or None (PASS).
        separable_from: :func:`separation` of the stations (mrad and mm).
    """

    stations: list
    setup: str
    differences: np.ndarray
    covariance: np.ndarray
    statistic: float
    dof: int
    p_value: float
    rotation_mrad: np.ndarray
    translation_mm: np.ndarray
    allowed_rotation_mrad: np.ndarray
    allowed_translation_mm: np.ndarray
    fits: dict
    moved: str | None
    separable_from: float
    reprojection_px: np.ndarray | None = None
    warnings: list = field(default_factory=list)
    #: ``revisit`` (the session's stations) or ``probe`` (a probe from where the arm stands, :func:`probe_test`).
    kind: str = "revisit"
    #: ``probe``: the far side seen from here less the stored one, ``(6,)`` rad and m (a board move
    #: and the arm's absolute error at this pose, which a probe cannot tell apart).
    far_side_offset: np.ndarray | None = None

    @property
    def verdict(self) -> str:
        return FAIL if self.p_value < ALPHA else PASS

    @property
    def separable(self) -> bool:
        return self.separable_from <= SEPARABLE_LIMIT

    def separation_line(self) -> str:
        """One line saying whether these stations tell a camera move from a board move (a probe: from
        what size on it sees a camera move, and what it cannot see)."""
        k = len(self.stations)
        if self.kind == "probe":
            offset = self.far_side_offset
            seen = ("cannot see a camera move" if math.isinf(self.separable_from)
                    else f"sees a camera move from {self.separable_from:.2g} mm or mrad on")
            return (f"this probe of {k} stations {seen}; a board move cannot be told from the arm's absolute error "
                    f"at a pose the session never visited: the far side seen from here is "
                    f"{np.linalg.norm(offset[3:]) * 1e3:.2f} mm, {np.linalg.norm(offset[:3]) * 1e3:.2f} mrad from the "
                    "stored one (check the session's stations, without --from-here, to test the board)")
        if math.isinf(self.separable_from):
            return (f"these {k} station(s) cannot tell a camera move from a board move (some change of one looks "
                    "exactly like a change of the other from them): revisit 3 or more (--stations)")
        if self.separable:
            return (f"these {k} stations tell a camera move from a board move from {self.separable_from:.2g} mm or "
                    "mrad on")
        return (f"these {k} stations tell a camera move from a board move only from {self.separable_from:.2g} mm or "
                "mrad on: revisit more (--stations) to tell them apart")

    def what_moved(self) -> str | None:
        """One clause: what moved and by how much (None on PASS)."""
        if self.moved is None:
            return None
        names = parts(self.setup)
        if self.moved in ("camera", "board"):
            fit = self.fits[self.moved]
            return f"{names[self.moved]} by {fit.translation_mm:.2f} mm and {fit.rotation_mrad:.2f} mrad"
        if self.moved == "arm" and self.kind == "probe":
            return ("no move of the camera on the flange explains the differences: the arm itself changed (a joint, "
                    "a link), or more than one part moved")
        if self.moved == "arm":
            return ("no single rigid motion of the camera or of the board explains the differences: the arm itself "
                    "changed (a joint, a link, its base), or more than one part moved")
        best = min(self.fits.values(), key=lambda f: f.statistic)
        how = ("these stations cannot tell the two apart" if not self.separable
               else "the differences fit both alike")
        return (f"the camera or the board moved ({how}; as the {best.part}: {best.translation_mm:.2f} mm, "
                f"{best.rotation_mrad:.2f} mrad)")

    def line(self) -> str:
        """The answer in one line: the word, the figures beside what the model allows, what moved."""
        rot, trans = _rms(self.rotation_mrad), _rms(self.translation_mm)
        what = "stations revisited" if self.kind == "revisit" else "probe stations from here"
        figures = (f"{len(self.stations)} {what}: camera poses off by {rot:.3f} mrad, {trans:.3f} mm RMS "
                   f"against {_rms(self.allowed_rotation_mrad):.3f} mrad, {_rms(self.allowed_translation_mm):.3f} mm "
                   "allowed")
        if self.reprojection_px is not None:
            figures += f", {_rms(self.reprojection_px):.2f} px"
        figures += (f" (chi-square {self.statistic:.1f} on {self.dof}, p = {self.p_value:.2g}, "
                    f"{ALPHA:.0%} false alarms)")
        moved = self.what_moved()
        return f"{self.verdict}: {figures}" + (f"; {moved}" if moved else "")

    def to_dict(self) -> dict:
        return {
            "verdict": self.verdict, "stations": list(self.stations), "statistic": self.statistic, "dof": self.dof,
            "p_value": self.p_value, "alpha": ALPHA, "tolerance": TOLERANCE,
            "rotation_mrad": self.rotation_mrad.tolist(), "translation_mm": self.translation_mm.tolist(),
            "rms_rotation_mrad": _rms(self.rotation_mrad), "rms_translation_mm": _rms(self.translation_mm),
            "allowed_rotation_mrad": self.allowed_rotation_mrad.tolist(),
            "allowed_translation_mm": self.allowed_translation_mm.tolist(),
            "reprojection_px": None if self.reprojection_px is None else self.reprojection_px.tolist(),
            "rms_reprojection_px": None if self.reprojection_px is None else _rms(self.reprojection_px),
            "moved": self.moved, "what_moved": self.what_moved(),
            "fits": {name: fit.to_dict() for name, fit in self.fits.items()},
            "separable_from": None if math.isinf(self.separable_from) else self.separable_from,
            "separable": self.separable, "line": self.line(), "warnings": list(self.warnings), "kind": self.kind,
            "far_side_offset_rad_m": None if self.far_side_offset is None else self.far_side_offset.tolist(),
        }


def _rms(values) -> float:
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")


def _p_value(statistic: float, dof: int) -> float:
    return float(chi2_sf(statistic / TOLERANCE**2, dof)) if dof > 0 else 1.0


def _fit(part: str, z: np.ndarray, a: np.ndarray) -> PartFit:
    change, *_ = np.linalg.lstsq(a, z, rcond=None)
    statistic = float(np.sum((z - a @ change) ** 2))
    dof = len(z) - a.shape[1]
    return PartFit(part, change, statistic, dof, _p_value(statistic, dof))


def _moved(fits: dict, separable: bool) -> str:
    """The part that moved, from the two fits (module docstring)."""
    camera, board = fits["camera"], fits["board"]
    best, other = (camera, board) if camera.statistic <= board.statistic else (board, camera)
    if best.p_value < ALPHA:
        return "arm"
    if not separable or other.statistic - best.statistic < ATTRIBUTION_MARGIN * TOLERANCE**2:
        return "camera or board"
    return best.part


def drift_test(x, y, setup: str, recorded_gripper2base, recorded_target2cam, recorded_camera_covariance,
               gripper2base, target2cam, camera_covariance, noise: NoiseModel, stations=None) -> DriftTest:
    """The revisit test of stations visited again (module docstring).

    Args:
        x, y: ``(4, 4)`` the stored X and far side.
        recorded_gripper2base, recorded_target2cam: ``(K, 4, 4)`` the stations as the session
            recorded them; recorded_camera_covariance: ``(K, 6, 6)`` their measured PnP covariance.
        gripper2base, target2cam, camera_covariance: the same stations visited now.
        noise: the stored noise model (its robot part is used).
        stations: the stations' names.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    g0, c0 = np.asarray(recorded_gripper2base, dtype=float), np.asarray(recorded_target2cam, dtype=float)
    g1, c1 = np.asarray(gripper2base, dtype=float), np.asarray(target2cam, dtype=float)
    if len(g0) == 0 or len(g0) != len(g1):
        raise BadInputError(f"the revisit needs the same stations recorded and measured: got {len(g0)} and {len(g1)}")
    d = loop_discrepancy(g1, c1, x, y, setup) - loop_discrepancy(g0, c0, x, y, setup)
    cov = (revisit_covariance(g1, c1, x, y, setup, noise, camera_covariance)
           + revisit_covariance(g0, c0, x, y, setup, noise, recorded_camera_covariance))
    w = _whitened(cov)
    z = (w @ d[..., None]).reshape(-1)
    statistic = float(z @ z)
    dof = z.size
    jacobian = parameter_jacobian(g1, c1, x, y, setup)
    fits = {"camera": _fit("camera", z, _stack(w, jacobian[..., :6])),
            "board": _fit("board", z, _stack(w, jacobian[..., 6:]))}
    separable_from = separation(jacobian, cov)
    p = _p_value(statistic, dof)
    moved = _moved(fits, separable_from <= SEPARABLE_LIMIT) if p < ALPHA else None
    allowed_rot = TOLERANCE * np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2)) * 1e3
    allowed_trans = TOLERANCE * np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2)) * 1e3
    names = list(stations) if stations is not None else list(range(len(g0)))
    return DriftTest(names, setup, d, cov, statistic, dof, p, np.linalg.norm(d[:, :3], axis=1) * 1e3,
                     np.linalg.norm(d[:, 3:], axis=1) * 1e3, allowed_rot, allowed_trans, fits, moved, separable_from)


def probe_test(x, y, setup: str, gripper2base, target2cam, camera_covariance, noise: NoiseModel,
               stations=None) -> DriftTest:
    """The test of a probe from where the arm stands (stations the session never visited).

    At a new pose the arm's absolute error does not cancel, but over a probe's small motions it
    barely changes: the loop discrepancies ``e_k`` of the stored X and Y are then one constant ``b``
    (the far side as seen from here: a board move and the arm's error at this pose together) plus
    each station's noise. ``b`` is fitted, and the chi-square left (``6K - 6`` dof) is the test; a
    camera move adds ``J_X,k delta``, which varies with the probe's turns (its fit names the camera).
    So a probe tests the camera on the flange and cannot see a board move.

    Args:
        gripper2base, target2cam: ``(K, 4, 4)`` the probe's stations as measured now, the start first;
        camera_covariance: ``(K, 6, 6)`` their PnP covariance; noise: the robot part is used.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    g, c = np.asarray(gripper2base, dtype=float), np.asarray(target2cam, dtype=float)
    if len(g) < 3:
        raise BadInputError(f"a probe needs at least 3 measured stations, got {len(g)}: jog the arm to a clearer view")
    e = loop_discrepancy(g, c, x, y, setup)
    cov = revisit_covariance(g, c, x, y, setup, noise, camera_covariance)
    w = _whitened(cov)
    z = (w @ e[..., None]).reshape(-1)
    common = w.reshape(-1, 6)  # the whitened design of the constant b
    offset, *_ = np.linalg.lstsq(common, z, rcond=None)
    residual = z - common @ offset
    statistic, dof = float(residual @ residual), z.size - 6
    jacobian_x = _stack(w, parameter_jacobian(g, c, x, y, setup)[..., :6])
    both = np.hstack([common, jacobian_x])
    camera = _fit("camera", z, both)
    camera = PartFit("camera", camera.change[6:], camera.statistic, camera.dof, camera.p_value)
    q, _ = np.linalg.qr(common)
    seen = jacobian_x * _SCALE - q @ (q.T @ (jacobian_x * _SCALE))
    smallest = np.linalg.eigvalsh(seen.T @ seen)[0]
    detectable_from = math.inf if smallest <= 1e-12 else math.sqrt(ATTRIBUTION_MARGIN * TOLERANCE**2 / smallest)
    p = _p_value(statistic, dof)
    moved = None if p >= ALPHA else ("camera" if camera.p_value >= ALPHA else "arm")
    d = e - offset  # each station's discrepancy less the common part
    allowed_rot = TOLERANCE * np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2)) * 1e3
    allowed_trans = TOLERANCE * np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2)) * 1e3
    names = list(stations) if stations is not None else list(range(len(g)))
    return DriftTest(names, setup, d, cov, statistic, dof, p, np.linalg.norm(d[:, :3], axis=1) * 1e3,
                     np.linalg.norm(d[:, 3:], axis=1) * 1e3, allowed_rot, allowed_trans, {"camera": camera}, moved,
                     detectable_from, kind="probe", far_side_offset=offset)


def predicted_target2cam(recorded_gripper2base, recorded_target2cam, gripper2base, x, setup: str) -> np.ndarray:
    """``(K, 4, 4)`` the camera poses the stored X predicts at the flange poses ``gripper2base`` from the
    recorded visits: the far side each recorded visit saw (``M_k X C_k``), seen again from ``M'_k``:
    ``inv(X) inv(M'_k) M_k X C_k``."""
    m0 = robot_side(np.asarray(recorded_gripper2base, dtype=float), setup)
    m1 = robot_side(np.asarray(gripper2base, dtype=float), setup)
    x = np.asarray(x, dtype=float)
    return invert(x)[None] @ invert(m1) @ m0 @ x @ np.asarray(recorded_target2cam, dtype=float)


def choose_stations(gripper2base, target2cam, x, y, setup: str, noise: NoiseModel, camera_covariance, count: int,
                    start=None) -> tuple[list[int], float]:
    """The ``count`` recorded stations to revisit, in visiting order, and their :func:`separation`.

    Stations that tell a camera move from a board move best (their separation, with each station's
    noise counted twice as the revisit's is) are chosen; among those within 25 % of the best, the
    one with the shortest path from ``start`` (``(4, 4)``, the flange now; default the first station).

    Args:
        gripper2base, target2cam: ``(N, 4, 4)`` the recorded stations; camera_covariance ``(N, 6, 6)``.
        count: how many (1 to N).
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    n = len(g)
    if not 1 <= count <= n:
        raise BadInputError(f"{count} stations to revisit: give 1 to {n} (the session's usable stations)")
    cov = 2.0 * revisit_covariance(g, c, x, y, setup, noise, camera_covariance)
    jacobian = parameter_jacobian(g, c, x, y, setup)
    w = _whitened(cov)
    a_k = (w @ jacobian[..., :6]) * _SCALE
    b_k = (w @ jacobian[..., 6:]) * _SCALE

    def score(subset) -> float:
        idx = list(subset)
        a, b = a_k[idx].reshape(-1, 6), b_k[idx].reshape(-1, 6)
        if a.shape[0] <= 6:
            return 0.0
        return float(min(np.linalg.eigvalsh(_orthogonal_information(a, b))[0],
                         np.linalg.eigvalsh(_orthogonal_information(b, a))[0]))

    origin = g[0] if start is None else np.asarray(start, dtype=float)
    if math.comb(n, count) <= MAX_SUBSETS:
        scored = [(score(s), s) for s in itertools.combinations(range(n), count)]
        best = max(v for v, _ in scored)
        close = [s for v, s in scored if v >= 0.75 * best]
        chosen = min(close, key=lambda s: _path(origin, g, _order(origin, g, s)))
    else:  # greedy: from the station nearest the flange, add the one that helps most
        chosen = [min(range(n), key=lambda k: _step(origin, g[k]))]
        while len(chosen) < count:
            rest = [k for k in range(n) if k not in chosen]
            chosen.append(max(rest, key=lambda k: score(chosen + [k])))
    order = _order(origin, g, chosen)
    return order, separation(jacobian[order], cov[order])


#: A rotation of the flange costs as much time as this many metres of travel per radian (m/rad):
#: the default move's 0.1 m/s against the arm's angular speed cap of 0.5 rad/s.
_METRES_PER_RADIAN = 0.2


def _step(a: np.ndarray, b: np.ndarray) -> float:
    """How far the flange goes from ``a`` to ``b`` (m, a rotation counted by :data:`_METRES_PER_RADIAN`)."""
    angle = math.acos(max(-1.0, min(1.0, (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0)))
    return max(float(np.linalg.norm(a[:3, 3] - b[:3, 3])), _METRES_PER_RADIAN * angle)


def _order(origin: np.ndarray, g: np.ndarray, subset) -> list[int]:
    """``subset`` ordered nearest first from ``origin``."""
    left, order, here = [int(k) for k in subset], [], origin
    while left:
        nearest = min(left, key=lambda k: _step(here, g[k]))
        order.append(nearest)
        left.remove(nearest)
        here = g[nearest]
    return order


def _path(origin: np.ndarray, g: np.ndarray, order) -> float:
    """The length of the path from ``origin`` through the stations ``order`` (as :func:`_step`)."""
    here, total = origin, 0.0
    for k in order:
        total += _step(here, g[k])
        here = g[k]
    return total
