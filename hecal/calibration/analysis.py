"""Motion analysis: can these stations determine the hand-eye transform? (Chen 1991, Sec. 5)

Every station pair gives a robot motion ``A`` and a camera motion ``B`` (see :mod:`hecal.geometry.motions`);
using every pair includes every composite motion. Each robot motion is classified as

* ``screw``: a well-defined screw (rotation clearly above the noise);
* ``translation``: a pure translation (theta = 0: no axis; it fixes a direction of R_X only);
* ``half-turn``: theta = pi with d = 0, whose axis direction is ambiguous in sign;

and the screw axes together give Chen's verdict:

* ``unique``: two screws with non-parallel axes (skew or intersecting);
* ``translation-free``: all axes parallel but not all one line: R_X is unique, t_X is free along
  the common axis direction (named in the result);
* ``ambiguous``: only half-turns with d = 0 give a second axis direction: the sign is undetermined;
* ``undetermined``: coaxial motions, pure translations only, or no motion at all.

The screw invariants ``theta_A = theta_B`` and ``d_A = d_B`` must hold for every motion. A station
that breaks them with most of its partners (a pose read before the arm settled, a wrong frame) is
named an outlier by consensus: the median over its pairs of the normalised violation, not one
threshold on one pair.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hecal.errors import DegenerateMotionError
from hecal.geometry.motions import FRAMES, check_setup, relative_motions, robot_side, station_pairs
from hecal.geometry.noise import NoiseModel
from hecal.geometry.screw import axis_angle_between, screws_from_transforms

#: A station whose median chi-square (2 dof) of invariant violations exceeds this is an outlier.
#: For a good station the median is about 1.39; 12 (about 3.5 sigma) keeps false alarms rare on
#: real data whose noise is not quite Gaussian.
OUTLIER_CHI2 = 12.0
CHI2_1_MEDIAN = 0.4549
#: Below this many stations no station is judged an outlier: each has too few partners (on
#: Tsai & Lenz's ring with N = 5, 1 % of clean sets lost a station).
MIN_STATIONS_FOR_OUTLIERS = 6
#: Axes closer than this (rad) are parallel even without noise; lines closer than this (m) coincide.
MIN_AXIS_SEPARATION = np.radians(1.0)
MIN_LINE_SEPARATION = 1e-3
#: The largest hand-eye offset |t_X| (m) the screw-invariant check allows for when a near-pure
#: translation rotates a little (:class:`_SecondInvariant`).
MAX_HAND_EYE_OFFSET_M = 0.2
#: Motions rotating less than this (rad) are pure translations even without noise.
MIN_SCREW_ANGLE = np.radians(0.5)
#: Below this angle between the two most different axes the answer is poorly determined.
WEAK_AXIS_SEPARATION = np.radians(10.0)

UNIQUE = "unique"
TRANSLATION_FREE = "translation-free"
AMBIGUOUS = "ambiguous"
UNDETERMINED = "undetermined"


@dataclass
class MotionAnalysis:
    """What the motions of a station set determine.

    Attributes:
        verdict: ``unique``, ``translation-free``, ``ambiguous`` or ``undetermined``.
        message: one line saying what is (not) determined and which motion would fix it.
        setup: ``eye-in-hand`` or ``eye-to-hand``; ``frame``: the frame of the robot motions.
        pairs: ``(P, 2)`` station pairs analysed; ``kinds``: ``(P,)`` motion class of each.
        theta_rad, d_m: ``(P,)`` robot-side screw angle and translation along the axis.
        free_direction: ``(3,)`` unit direction (in ``frame``) along which t_X is free, or None.
        axis_separation_rad: largest angle between two well-defined screw axes (rad).
        determining_pair: the two motions (as station pairs) with the most different axes.
        station_scores: ``(N,)`` per station, the median over its motions of the chi-square
            (2 dof) of the screw-invariant differences (about 1.4 for a good station).
        station_names: the names used in messages and in :meth:`to_dict` (default: indices).
        outliers: station index -> reason, for stations that break the invariants.
        warnings: lines worth telling the user (weak conditioning, outliers found).
        noise_rotation_rad, noise_translation_m: the invariant noise scales used.
        theta_difference_rad, d_difference_m: ``(P,)`` how far each motion breaks Chen's
            invariants: ``|theta_A - theta_B|`` (rad) and ``|d_A - d_B|`` (m; ``||t_A| - |t_B||``
            for a near-pure translation, see :class:`_SecondInvariant`).
    """

    verdict: str
    message: str
    setup: str
    frame: str
    pairs: np.ndarray
    kinds: np.ndarray
    theta_rad: np.ndarray
    d_m: np.ndarray
    free_direction: np.ndarray | None
    axis_separation_rad: float
    determining_pair: tuple | None
    station_scores: np.ndarray
    outliers: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    noise_rotation_rad: float = 0.0
    noise_translation_m: float = 0.0
    station_names: list | None = None
    theta_difference_rad: np.ndarray | None = None
    d_difference_m: np.ndarray | None = None

    @property
    def determined(self) -> bool:
        return self.verdict == UNIQUE

    def counts(self) -> dict:
        kinds, counts = np.unique(self.kinds, return_counts=True)
        return {str(k): int(c) for k, c in zip(kinds, counts)}

    def name(self, station: int):
        """The name of station index ``station`` (its index when no names were given)."""
        return self.station_names[station] if self.station_names is not None else int(station)

    def to_dict(self) -> dict:
        """JSON-ready summary (angles in rad, lengths in m); stations by name."""
        return {
            "verdict": self.verdict,
            "message": self.message,
            "frame": self.frame,
            "motions_analysed": int(len(self.pairs)),
            "motion_kinds": self.counts(),
            "axis_separation_rad": float(self.axis_separation_rad),
            "determining_pair": None
            if self.determining_pair is None
            else [list(map(int, p)) for p in self.determining_pair],
            "free_direction": None if self.free_direction is None else [float(v) for v in self.free_direction],
            "outliers": {str(self.name(k)): v for k, v in self.outliers.items()},
            "station_scores_chi2": {str(self.name(k)): float(v) for k, v in enumerate(self.station_scores)},
            "warnings": list(self.warnings),
            "invariant_noise_rotation_rad": self.noise_rotation_rad,
            "invariant_noise_translation_m": self.noise_translation_m,
        }


def analyze(
    gripper2base,
    target2cam,
    setup: str = "eye-in-hand",
    sigma: NoiseModel | None = None,
    station_names=None,
) -> MotionAnalysis:
    """Chen's uniqueness analysis and the screw-invariant consistency check of a station set.

    Args:
        gripper2base: ``(N, 4, 4)`` flange poses in the base frame (m), validated.
        target2cam: ``(N, 4, 4)`` target poses in the camera frame (m), validated.
        setup: ``"eye-in-hand"`` or ``"eye-to-hand"``.
        sigma: optional :class:`NoiseModel`; it sets the floor of the noise scales, which are
            otherwise estimated robustly from the invariants themselves.
        station_names: optional names used in messages (default: the station indices).
    """
    check_setup(setup)
    n = len(gripper2base)
    names = list(station_names) if station_names is not None else list(range(n))
    robot = robot_side(gripper2base, setup)
    pairs = station_pairs(n, 12)
    a, b = relative_motions(robot, target2cam, pairs)
    sa, sb = screws_from_transforms(a), screws_from_transforms(b)

    lever = _lever(sa, a, robot, target2cam, pairs)
    noise_rot = _rotation_noise(sa, sb, sigma)
    invariant = _SecondInvariant(sa, sb, a, b, robot, target2cam, pairs, noise_rot)
    noise_trans = _translation_noise(invariant, lever, noise_rot, sigma)
    chi2 = _invariant_violation(sa, sb, invariant, lever, noise_rot, noise_trans)
    scores, outliers = _consensus_outliers(pairs, chi2, n, names, sa, sb, invariant)

    good_pairs = ~np.isin(pairs, list(outliers)).any(axis=1)
    kinds = _classify(sa, noise_rot, noise_trans)
    verdict = _verdict(sa, kinds, good_pairs, pairs, noise_rot, noise_trans, setup, names)
    warnings = []
    if outliers:
        warnings.append(
            "stations "
            + ", ".join(str(names[i]) for i in outliers)
            + " break the screw invariants (theta_A = theta_B, d_A = d_B): "
            + "check that the pose was read after the arm settled"
        )
    if verdict["verdict"] == UNIQUE and verdict["separation"] < WEAK_AXIS_SEPARATION:
        warnings.append(
            f"the rotation axes differ by at most {np.degrees(verdict['separation']):.1f} deg: "
            "the result will be poorly determined; add stations rotated about other axes"
        )
    return MotionAnalysis(
        verdict=verdict["verdict"],
        message=verdict["message"],
        setup=setup,
        frame=FRAMES[setup][2],
        pairs=pairs,
        kinds=kinds,
        theta_rad=sa.theta,
        d_m=sa.d,
        free_direction=verdict["free"],
        axis_separation_rad=float(verdict["separation"]),
        determining_pair=verdict["pair"],
        station_scores=scores,
        outliers=outliers,
        warnings=warnings,
        noise_rotation_rad=float(noise_rot),
        noise_translation_m=float(noise_trans),
        station_names=names,
        theta_difference_rad=np.abs(sa.theta - sb.theta),
        d_difference_m=invariant.difference(),
    )


def require_unique(analysis: MotionAnalysis) -> None:
    """Raise :class:`DegenerateMotionError` unless the verdict is ``unique``."""
    if not analysis.determined:
        raise DegenerateMotionError(analysis.message, analysis)


def _floors(sigma) -> tuple[float, float]:
    """Floors (rad, m) of the invariant noise scales: from a given noise model, else tiny."""
    floor_rot, floor_trans = 1e-7, 1e-7
    if sigma is not None:
        var = sigma.per_axis_variances()
        floor_rot = max(np.sqrt(2 * (var[0] + var[2])), floor_rot)
        floor_trans = max(np.sqrt(2 * (var[1] + var[3])), floor_trans)
    return floor_rot, floor_trans


def _rotation_noise(sa, sb, sigma) -> float:
    """Robust ``sigma_theta`` (rad): ``theta_A - theta_B`` scatters with it; fitted so that the
    squared normalised differences have the median of a chi-square with one degree of freedom
    (0.455), which ignores a minority of bad stations. A given noise model sets a floor."""
    floor_rot = _floors(sigma)[0]
    if len(sa) == 0:
        return floor_rot
    return max(float(np.median(np.abs(sa.theta - sb.theta))) / np.sqrt(CHI2_1_MEDIAN), floor_rot)


def _translation_noise(invariant, lever, noise_rot, sigma) -> float:
    """Robust ``sigma_d`` (m): the second invariant's difference scatters with
    ``sqrt(sigma_d^2 + (sigma_theta * lever)^2)``, where ``lever`` (m) is how far a rotation error
    moves it; fitted like :func:`_rotation_noise`."""
    floor_trans = _floors(sigma)[1]
    if len(lever) == 0:
        return floor_trans
    d_d2 = invariant.difference() ** 2
    rot_part = (noise_rot * invariant.lever(lever)) ** 2

    def median_z2(noise_trans):
        return np.median(d_d2 / (noise_trans**2 + rot_part))

    if median_z2(floor_trans) <= CHI2_1_MEDIAN:
        return floor_trans
    low, high = np.log(floor_trans), np.log(max(np.sqrt(np.max(d_d2)), floor_trans) * 10)
    for _ in range(60):  # bisection in log scale: median_z2 falls as noise_trans grows
        mid = 0.5 * (low + high)
        low, high = (mid, high) if median_z2(np.exp(mid)) > CHI2_1_MEDIAN else (low, mid)
    return float(np.exp(high))


class _SecondInvariant:
    """The invariant checked beside ``theta_A = theta_B``, per motion.

    For a screw it is Chen's ``d_A = d_B`` (the translation along the axis). A motion that barely
    rotates (both angles under the translation threshold of :func:`_classify`) has an axis made of
    noise, so its ``d = t . n`` is noise too; for it the invariant is ``|t_A| = |t_B|``, since for a
    pure translation ``t_A = R_X t_B`` (Tsai & Lenz eq. 15 with ``R_gij = I``). The small rotation
    it has moves ``t_A`` by up to ``theta |t_X|``: that much is allowed, for ``|t_X|`` up to
    :data:`MAX_HAND_EYE_OFFSET_M`.
    """

    def __init__(self, sa, sb, a, b, robot, target2cam, pairs, noise_rot):
        threshold = max(MIN_SCREW_ANGLE, 6 * noise_rot)
        self.translation = (sa.theta < threshold) & (sb.theta < threshold)
        self.sa, self.sb = sa, sb
        self.t_a = np.linalg.norm(a[:, :3, 3], axis=1)
        self.t_b = np.linalg.norm(b[:, :3, 3], axis=1)
        i = pairs[:, 0]
        self.reach = np.linalg.norm(target2cam[i, :3, 3], axis=1) + np.linalg.norm(robot[i, :3, 3], axis=1)

    def difference(self) -> np.ndarray:
        """``(P,)`` m: ``|d_A - d_B|`` for screws, ``||t_A| - |t_B||`` less the allowance for translations."""
        slack = np.maximum(self.sa.theta, self.sb.theta) * MAX_HAND_EYE_OFFSET_M
        lengths = np.maximum(np.abs(self.t_a - self.t_b) - slack, 0.0)
        return np.where(self.translation, lengths, _d_difference(self.sa, self.sb))

    def lever(self, lever) -> np.ndarray:
        """``(P,)`` m: how far a rotation error moves the invariant (for a translation: its length
        turned through the target and flange ranges, not through a noisy axis)."""
        return np.where(self.translation, self.reach, lever)


def _lever(sa, a, robot, target2cam, pairs) -> np.ndarray:
    """``(P,)`` how far (m) a rotation error of the measurements moves ``d`` of each motion.

    Through the axis direction (``|t_A| / (2 sin(theta/2))``), the target range of the camera
    motion and, for robot-side poses far from their frame origin (eye-to-hand), the flange range.
    """
    t = np.linalg.norm(a[:, :3, 3], axis=1)
    i = pairs[:, 0]
    reach_cam = np.linalg.norm(target2cam[i, :3, 3], axis=1)
    reach_robot = np.linalg.norm(robot[i, :3, 3], axis=1)
    return t / np.maximum(2 * np.sin(sa.theta / 2), 0.05) + reach_cam + reach_robot


def _d_difference(sa, sb) -> np.ndarray:
    # Near a half-turn the axis sign of A and B is arbitrary, and d flips with it.
    half = (sa.theta > np.pi - 0.1) | (sb.theta > np.pi - 0.1)
    return np.where(half, np.abs(np.abs(sa.d) - np.abs(sb.d)), np.abs(sa.d - sb.d))


def _invariant_violation(sa, sb, invariant, lever, noise_rot, noise_trans) -> np.ndarray:
    """``(P,)`` chi-square (2 dof) of each motion's invariant differences, normalised by the noise."""
    z_theta2 = ((sa.theta - sb.theta) / noise_rot) ** 2
    z_d2 = invariant.difference() ** 2 / (noise_trans**2 + (noise_rot * invariant.lever(lever)) ** 2)
    return z_theta2 + z_d2


def _median_per_station(pairs, values, n) -> np.ndarray:
    """``(n,)`` median of ``values`` ``(P,)`` over the pairs each station takes part in (0 if none)."""
    station = np.concatenate([pairs[:, 0], pairs[:, 1]])
    value = np.concatenate([values, values])
    order = np.lexsort((value, station))
    station, value = station[order], value[order]
    counts = np.bincount(station, minlength=n)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    low = start + (counts - 1) // 2
    high = start + counts // 2
    has = counts > 0
    medians = np.zeros(n)
    medians[has] = 0.5 * (value[low[has]] + value[high[has]])
    return medians


def _consensus_outliers(pairs, chi2, n, names, sa, sb, invariant):
    scores = _median_per_station(pairs, chi2, n)
    outliers = {}
    if n < MIN_STATIONS_FOR_OUTLIERS:
        return scores, outliers  # too few stations for a majority to judge by
    suspects = np.flatnonzero(scores > OUTLIER_CHI2)
    # Worst first, and never more than a minority: the rest must still outvote them.
    for station in suspects[np.argsort(-scores[suspects])][: (n - 3) // 2]:
        mine = (pairs == station).any(axis=1)
        d_theta = np.median(np.abs(sa.theta[mine] - sb.theta[mine]))
        d_d = np.median(invariant.difference()[mine])
        outliers[int(station)] = (
            f"station {names[station]} breaks the screw invariants with most other stations "
            f"(median |theta_A - theta_B| = {np.degrees(d_theta):.3f} deg, "
            f"|d_A - d_B| = {d_d * 1e3:.2f} mm): pose read before the arm settled, "
            "or a mismatched frame?"
        )
    return scores, outliers


def _classify(sa, noise_rot, noise_trans) -> np.ndarray:
    min_angle = max(MIN_SCREW_ANGLE, 6 * noise_rot)
    kinds = np.full(len(sa), "screw", dtype=object)
    kinds[sa.theta < min_angle] = "translation"
    half = (sa.theta > np.pi - max(1e-3, 6 * noise_rot)) & (np.abs(sa.d) < max(MIN_LINE_SEPARATION, 6 * noise_trans))
    kinds[half] = "half-turn"
    return kinds


def _direction_name(v: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(v)))
    if np.abs(v[axis]) > np.cos(np.radians(10)):
        return "xyz"[axis]
    return "({:.2f}, {:.2f}, {:.2f})".format(*v)


def _perpendicular_hint(v: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(v)))
    if np.abs(v[axis]) > np.cos(np.radians(10)):
        others = [c for k, c in enumerate("xyz") if k != axis]
        return f"{others[0]} or {others[1]}"
    return f"an axis perpendicular to {_direction_name(v)}"


def _verdict(sa, kinds, good_pairs, pairs, noise_rot, noise_trans, setup, names) -> dict:
    frame = FRAMES[setup][2]
    n_stations = len(names)
    result = {"verdict": UNDETERMINED, "free": None, "separation": 0.0, "pair": None}
    if n_stations < 3:
        result["message"] = (
            f"{n_stations} station(s) give at most one motion: record at least 3 stations, "
            "rotated about two different axes"
        )
        return result
    screws = (kinds == "screw") & good_pairs
    halves = (kinds == "half-turn") & good_pairs
    trans = (kinds == "translation") & good_pairs & (np.abs(sa.d) > max(1e-4, 6 * noise_trans))
    sep, pair = _max_axis_separation(sa.n, screws, sa.theta, noise_rot)
    result["separation"] = sep
    if pair is not None and sep > _axis_threshold(sa.theta[list(pair)], noise_rot):
        result["pair"] = tuple(tuple(int(v) for v in pairs[k]) for k in pair)
        result["verdict"] = UNIQUE
        result["message"] = (
            f"unique: motions {_pair_name(pairs[pair[0]], names)} and "
            f"{_pair_name(pairs[pair[1]], names)} rotate about axes {np.degrees(sep):.1f} deg apart"
        )
        return result
    with_halves = screws | halves
    sep_h, pair_h = _max_axis_separation(sa.n, with_halves, sa.theta, noise_rot)
    if pair_h is not None and sep_h > _axis_threshold(sa.theta[list(pair_h)], noise_rot):
        result.update(verdict=AMBIGUOUS, separation=sep_h)
        result["message"] = (
            "ambiguous: the only motions with different axes are half-turns (180 deg, no "
            "translation along the axis), whose axis sign is undetermined: add a station rotated "
            "by a smaller angle about another axis"
        )
        return result
    if not np.any(with_halves):
        if np.any(trans):
            result["message"] = (
                "undetermined: the stations differ by pure translations only, which cannot fix "
                "the camera position: add stations rotated about two different axes"
            )
        else:
            result["message"] = (
                "undetermined: the stations do not move relative to each other: "
                "add stations rotated about two different axes"
            )
        return result
    axis = _principal_axis(sa.n[with_halves], sa.theta[with_halves])
    distinct_lines = _distinct_lines(sa, with_halves, axis, noise_rot, noise_trans)
    stations = sorted({int(s) for p in pairs[with_halves] for s in p})
    listed = ", ".join(str(names[s]) for s in stations[:8]) + (" ..." if len(stations) > 8 else "")
    dir_name = _direction_name(axis)
    hint = _perpendicular_hint(axis)
    translation_dirs = sa.n[trans]
    second_direction = (
        len(translation_dirs) and np.max(axis_angle_between(translation_dirs, axis)) > MIN_AXIS_SEPARATION
    )
    if distinct_lines or second_direction:
        result.update(verdict=TRANSLATION_FREE, free=axis)
        result["message"] = (
            f"translation-free: all rotation axes are parallel to {dir_name} in the {frame} frame "
            f"(stations {listed}): the rotation is determined but the position along {dir_name} "
            f"is not; add a station rotated about {frame} {hint}"
        )
    else:
        result["message"] = (
            f"undetermined: all motions rotate about one axis line along {dir_name} in the "
            f"{frame} frame (stations {listed}): neither the rotation about it nor the position "
            f"along it is determined; add stations rotated about {frame} {hint}"
        )
    return result


def _distinct_lines(sa, mask, axis, noise_rot, noise_trans) -> bool:
    """Whether the (parallel) axis lines of the masked screws are clearly not one line.

    Each line's offset perpendicular to ``axis`` is uncertain by about
    ``(s_d + 2 s_theta (|c| + |d|)) / (2 sin(theta/2))``: translation noise, and rotation noise
    swinging the axis about the frame origin. Lines differ when two offsets differ by more than
    six such sigmas (and by at least MIN_LINE_SEPARATION).
    """
    c, d, theta = sa.c[mask], sa.d[mask], sa.theta[mask]
    offsets = c - (c @ axis)[:, None] * axis
    sin_half = np.maximum(2 * np.sin(theta / 2), 0.05)
    uncertainty = (noise_trans + 2 * noise_rot * (np.linalg.norm(c, axis=1) + np.abs(d))) / sin_half
    ref = int(np.argmin(uncertainty))
    gap = np.linalg.norm(offsets - offsets[ref], axis=1)
    limit = np.maximum(MIN_LINE_SEPARATION, 6 * np.hypot(uncertainty, uncertainty[ref]))
    return bool(np.any(gap > limit))


def _axis_threshold(theta, noise_rot) -> float:
    """Angle (rad) below which two axes count as parallel, given their motions' angles."""
    axis_noise = noise_rot / np.maximum(2 * np.sin(np.asarray(theta) / 2), 1e-3)
    return max(MIN_AXIS_SEPARATION, 6 * float(np.sqrt(np.sum(axis_noise**2))))


def _principal_axis(n, theta) -> np.ndarray:
    weights = np.sin(theta / 2)
    _, _, vt = np.linalg.svd(n * weights[:, None], full_matrices=False)
    return vt[0]


def _max_axis_separation(n, mask, theta, noise_rot):
    """Largest angle (rad) between two masked axes, preferring well-conditioned motions."""
    idx = np.flatnonzero(mask)
    if len(idx) < 2:
        return 0.0, None
    # Judge by the motions with the larger angles: their axes are the trustworthy ones.
    order = idx[np.argsort(-theta[idx])][:400]
    axis = _principal_axis(n[order], theta[order])
    first = order[np.argmax(axis_angle_between(n[order], axis))]
    angle_to_first = axis_angle_between(n[order], n[first])
    second = order[np.argmax(angle_to_first)]
    return float(np.max(angle_to_first)), (int(first), int(second))


def _pair_name(pair, names) -> str:
    return f"{names[pair[0]]}->{names[pair[1]]}"
