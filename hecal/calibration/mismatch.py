"""Poses that no noise explains: a convention or units error, diagnosed with its likely fix.

A station set whose poses are each valid can still be impossible together: target poses given as
``cam2target``, the wrong ``--setup``, one side in millimetres, translations left out. The solvers
answer anyway (the ML noise estimate grows until it absorbs the error), so :func:`diagnose_mismatch`
looks at what no camera or robot noise produces:

* station residuals (measured against predicted ``target2cam``) whose median exceeds
  :data:`MISMATCH_ROTATION_RAD` or :data:`MISMATCH_TRANSLATION_M`;
* most motions breaking Chen's screw invariants ``theta_A = theta_B`` and ``d_A = d_B``
  (Chen 1991, Sec. 4.1, the screw congruence theorem) by more than :data:`INVARIANT_ROTATION_RAD` or
  :data:`INVARIANT_TRANSLATION_M`.

The invariants survive an inverted side or the wrong setup (each turns a motion into a conjugate
of its inverse, which has the same angle and pitch), so only the residuals catch those; a units
error or missing translations break ``d_A = d_B`` for nearly every motion.

Then it tries the usual mistakes one at a time (the other setup or an inverted side, one
side's translations scaled by 1000) with Tsai & Lenz's closed form, and names the one that makes the residuals
plausible. Real data sits far below the limits: MoveIt's 50 eye-to-hand pairs have median
residuals of 1.6 mrad / 4.2 mm, the ROS-Industrial ChArUco images 15 mrad / 4.7 mm.
"""

from __future__ import annotations

import numpy as np

from hecal.calibration.solvers.tsai import solve_tsai
from hecal.errors import BadInputError, HecalError, InconsistentPosesError
from hecal.geometry.motions import other_setup, robot_side
from hecal.geometry.se3 import average_transforms, invert, transform_distance

#: Median station residuals (rad, m) above which no camera or robot noise explains the poses.
MISMATCH_ROTATION_RAD = 0.1
MISMATCH_TRANSLATION_M = 0.05
#: A motion breaks Chen's invariants when |theta_A - theta_B| or |d_A - d_B| exceeds these (rad, m) ...
INVARIANT_ROTATION_RAD = 0.05
INVARIANT_TRANSLATION_M = 0.05
#: ... and the set is mismatched when more than this share of its motions do.
MISMATCH_MOTION_SHARE = 0.5
#: A candidate fix is named when it makes the residuals plausible and this many times smaller.
FIX_RATIO = 5.0
#: A fix that leaves the median flange or target distance below this (m) is no robot cell's.
MIN_CELL_TRANSLATION_M = 0.02
#: Translations shorter than this (m) count as zero.
ZERO_TRANSLATION_M = 1e-9
#: The other setup must fit this many times better before :func:`setup_hint` suggests it ...
SETUP_HINT_RATIO = 5.0
#: ... and the asked setup must fit worse than this (median station residual, m).
SETUP_HINT_FLOOR_M = 1e-3


def median_residuals(gripper2base, target2cam, setup: str) -> tuple[float, float] | None:
    """Median station residual (rad, m) of a quick Tsai & Lenz solve; None if it cannot solve.

    The residual of station i is the distance between the measured ``target2cam[i]`` and the one
    predicted from its robot pose: ``inv(X) inv(M_i) Y``, Y the mean of the loops ``M_i X C_i``.
    """
    robot = robot_side(gripper2base, setup)
    try:
        x, _ = solve_tsai(robot, target2cam)
        fixed = average_transforms(robot @ x @ target2cam)
    except (HecalError, ValueError, np.linalg.LinAlgError):
        return None
    rot, trans = transform_distance(target2cam, invert(x) @ invert(robot) @ fixed)
    if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(trans))):
        return None
    return float(np.median(rot)), float(np.median(trans))


def _score(residuals) -> float:
    """How far residuals ``(rad, m)`` are above the mismatch limits (1 = at a limit)."""
    return max(residuals[0] / MISMATCH_ROTATION_RAD, residuals[1] / MISMATCH_TRANSLATION_M)


def _scaled(a2b: np.ndarray, factor: float) -> np.ndarray:
    out = np.array(a2b, dtype=float)
    out[:, :3, 3] *= factor
    return out


def _candidates(gripper2base, target2cam, setup: str, setup_source: str | None = None):
    """``(fix, gripper2base, target2cam, setup)``: the usual mistakes, each undone; ``setup_source``
    names where the setup was given when not ``--setup`` (a session's ``session.yaml``).

    The other setup, inverted target poses and inverted flange poses are one candidate: each
    turns the loop ``M_i X C_i = Y`` into the other two (inverting it swaps the roles of X and Y),
    so they fit equally well and only the user can tell which was meant.
    """
    other = other_setup(setup)
    meant = f"--setup {other}" if setup_source is None else f"setup: {other} in {setup_source}"
    yield (f"they fit {other}: did you mean {meant}? If not, one side is inverted: cam2target given as "
           "target2cam, or base2gripper as gripper2base", gripper2base, target2cam, other)
    for name in ("target2cam", "gripper2base"):
        for factor, says in ((1e3, "1000 times too short: metres read as millimetres? check their unit (_m or _mm "
                                   "headers, --units)"),
                             (1e-3, "1000 times too long: millimetres read as metres? give them in metres (_mm "
                                    "headers, or --units mm for a file without units)")):
            fix = f"the {name} translations look {says}"
            if name == "target2cam":
                yield fix, gripper2base, _scaled(target2cam, factor), setup
            else:
                yield fix, _scaled(gripper2base, factor), target2cam, setup


def _cell_sized(gripper2base, target2cam) -> bool:
    """Whether both sides' translations are as long as a robot cell's (median over the stations)."""
    return all(MIN_CELL_TRANSLATION_M <= float(np.median(np.linalg.norm(stack[:, :3, 3], axis=1)))
               for stack in (gripper2base, target2cam))


def _zero_translations(gripper2base, target2cam) -> str | None:
    for name, stack in (("target2cam", target2cam), ("gripper2base", gripper2base)):
        if np.all(np.linalg.norm(stack[:, :3, 3], axis=1) < ZERO_TRANSLATION_M):
            return (f"every {name} translation is zero: those poses carry no position (no camera sits at the "
                    f"target, no flange at the base origin): export {name} with its translations")
    return None


def diagnose_mismatch(gripper2base, target2cam, setup: str, result=None, analysis=None,
                      setup_source: str | None = None) -> str | None:
    """One line naming a systematic mismatch of the poses and its likely fix, or None if they fit.

    Args:
        gripper2base: ``(N, 4, 4)`` flange poses in the base frame (m), validated.
        target2cam: ``(N, 4, 4)`` target poses in the camera frame (m), validated.
        setup: the setup they were solved as.
        result: the :class:`~hecal.calibration.pipeline.CalibrationResult` of these stations (its
            residuals and motion analysis); without it and without ``analysis`` a quick Tsai solve
            gives the residuals.
        analysis: a :class:`~hecal.calibration.analysis.MotionAnalysis` of stations that could not
            be solved (a :class:`~hecal.errors.DegenerateMotionError`'s): only the invariants judge.
        setup_source: where ``setup`` was given when not ``--setup`` (``DIR/session.yaml``), for the fix.
    """
    g = np.asarray(gripper2base, dtype=float)
    c = np.asarray(target2cam, dtype=float)
    zero = _zero_translations(g, c)
    if zero:
        return f"these poses cannot be one cell's: {zero}"
    if result is not None:
        given = (float(np.median(result.residual_rotation_rad)), float(np.median(result.residual_translation_m)))
        analysis = result.analysis
    elif analysis is None:
        given = median_residuals(g, c, setup)
    else:
        given = None
    evidence = []
    if given is not None and _score(given) > 1.0:
        evidence.append(
            f"the median station residual is {given[0] * 1e3:.1f} mrad / {given[1] * 1e3:.1f} mm, far above any "
            f"camera's or robot's noise (at most {MISMATCH_ROTATION_RAD * 1e3:.0f} mrad / "
            f"{MISMATCH_TRANSLATION_M * 1e3:.0f} mm)"
        )
    if analysis is not None and analysis.theta_difference_rad is not None and len(analysis.pairs):
        broken = (analysis.theta_difference_rad > INVARIANT_ROTATION_RAD) | \
            (analysis.d_difference_m > INVARIANT_TRANSLATION_M)
        if np.mean(broken) > MISMATCH_MOTION_SHARE:
            evidence.append(
                f"{int(np.sum(broken))} of {len(broken)} motions break Chen's invariants theta_A = theta_B, "
                f"d_A = d_B by more than {INVARIANT_ROTATION_RAD * 1e3:.0f} mrad or "
                f"{INVARIANT_TRANSLATION_M * 1e3:.0f} mm"
            )
    if not evidence:
        return None
    fix = _likely_fix(g, c, setup, setup_source)
    return f"these poses do not fit together as {setup}: {'; '.join(evidence)}: {fix}"


def _likely_fix(g, c, setup: str, setup_source: str | None = None) -> str:
    baseline = median_residuals(g, c, setup)
    best = None
    for fix, g2, c2, setup2 in _candidates(g, c, setup, setup_source):
        fitted = median_residuals(g2, c2, setup2) if _cell_sized(g2, c2) else None
        if fitted is not None and (best is None or _score(fitted) < _score(best[1])):
            best = (fix, fitted)
    if best is not None and _score(best[1]) < 1.0 and (
            baseline is None or _score(best[1]) * FIX_RATIO < _score(baseline)):
        fix, fitted = best
        return f"{fix} (then the residual is {fitted[0] * 1e3:.1f} mrad / {fitted[1] * 1e3:.1f} mm)"
    return ("neither the other setup, inverted target poses nor millimetres fit either: check that gripper2base is "
            "the flange pose in the base frame and target2cam the target pose in the camera frame, in metres")


def require_consistent(diagnosis: str | None, force: bool, warnings: list, action: str = "solve",
                       anyway: str | None = None) -> None:
    """Refuse a mismatched station set (:class:`InconsistentPosesError`) unless ``force``; with
    ``force`` the diagnosis goes into ``warnings`` (the result's, so ``--json`` has it too).
    ``action`` is what ``--force`` then does anyway (``"solve"``, ``"verify"``); ``anyway`` replaces
    the whole ``pass --force to ...`` ending (the command to give, when it is not the one run)."""
    if diagnosis is None:
        return
    if not force:
        raise InconsistentPosesError(f"{diagnosis}; {anyway or f'pass --force to {action} anyway'}")
    warnings.append(diagnosis)


def refuse_mismatch(gripper2base, target2cam, setup: str, result, force: bool, setup_source: str | None = None,
                    anyway: str | None = None, warnings: list | None = None) -> str | None:
    """The one rule for every solve, of a pose file or of a session folder: the stations ``result``
    used must fit together as ``setup`` (:func:`diagnose_mismatch`); otherwise refused in one line
    naming the likely fix, unless ``force`` (then the diagnosis joins ``warnings``, default ``result.warnings``).

    ``setup_source`` and ``anyway`` say where the setup is recorded and how to solve anyway when
    they are not ``--setup`` and ``--force`` (a session). Returns the diagnosis (None: they fit)."""
    used = result.stations_used
    diagnosis = diagnose_mismatch(np.asarray(gripper2base)[used], np.asarray(target2cam)[used], setup, result,
                                  setup_source=setup_source)
    require_consistent(diagnosis, force, result.warnings if warnings is None else warnings, anyway=anyway)
    return diagnosis


def setup_hint(gripper2base, target2cam, setup: str) -> str | None:
    """A hint when the poses fit the other setup far better (a wrong ``--setup``), else None.

    Both setups have the same rotation angles (and screw pitches), so only the fit tells them apart:
    the median station residual of a quick closed-form solve under each setup. For residuals too
    small for :func:`diagnose_mismatch`.
    """
    other = other_setup(setup)
    try:
        asked, alternative = (median_residuals(gripper2base, target2cam, s) for s in (setup, other))
    except BadInputError:
        return None
    if asked is None or alternative is None:
        return None
    if asked[1] > SETUP_HINT_FLOOR_M and alternative[1] * SETUP_HINT_RATIO < asked[1]:
        return (
            f"these poses fit {other} far better than {setup} (median station residual "
            f"{alternative[1] * 1e3:.1f} mm against {asked[1] * 1e3:.1f} mm): did you mean --setup {other}?"
        )
    return None
