"""The one final word on a calibration: ``PASS``, ``CHECK`` or ``FAIL``, the figures that earned it and
the next commands.

* ``FAIL``: the held-out stations are predicted far worse than the error model allows
  (:class:`hecal.calibration.consistency.ConsistencyTest` below its ``FAIL_ALPHA``): the answer
  cannot be trusted.
* ``CHECK``: the held-out prediction is worse than the model allows at the test's false-alarm rate
  (``ALPHA``), the camera's and the robot's lengths disagree (:mod:`hecal.calibration.scale`), the
  robot noise the solve estimated is more than an arm has (:data:`ROBOT_NOISE_LIMIT`: an estimated
  noise soaks up whatever else varies between stations, and the held-out test then measures
  against it; where another focal length makes the stations agree, :mod:`hecal.calibration.focal`'s
  ``focal_test``, the line names it), or no held-out check could be made (too few stations): look first.
* ``PASS``: none of these.

It reads the ``result.json`` entries (``verification.consistency``, ``scale``), so ``hecal solve``,
``hecal handeye`` and ``hecal report`` say the same word for the same folder.
"""

from __future__ import annotations

PASS, CHECK, FAIL = "PASS", "CHECK", "FAIL"

#: The most robot noise (RMS rotation rad, translation m) an estimate may need before it says more
#: than the arm: a UR-class arm's absolute accuracy with margin, and, once the arm's kinematic error
#: is corrected, its repeatability with margin. An estimate beyond it has absorbed something else
#: that varies between stations (a board or camera that moved, a TCP reported for the flange).
ROBOT_NOISE_LIMIT = (5e-3, 2e-3)
CORRECTED_ROBOT_NOISE_LIMIT = (1e-3, 3e-4)


def robot_noise_reasons(result: dict) -> list[str]:
    """One line for each robot noise in a result dict that is more than an arm has: the noise the
    solve estimated, and, where the arm error was solved but not used (and the scale is not off, which
    would explain it), the noise its fit left; empty when neither is."""
    reasons = []
    noise = result.get("noise") or {}
    if noise.get("estimated"):
        corrected = bool(noise.get("after_arm_error"))
        limit = CORRECTED_ROBOT_NOISE_LIMIT if corrected else ROBOT_NOISE_LIMIT
        rotation, translation = noise.get("robot_rotation_rad", 0.0), noise.get("robot_translation_m", 0.0)
        if rotation > limit[0] or translation > limit[1]:
            how = "repeats to once its kinematic error is corrected" if corrected else "is off by"
            reasons.append(f"the robot noise the solve had to assume ({rotation * 1e3:.2f} mrad, "
                           f"{translation * 1e3:.2f} mm RMS) is more than an arm {how} ({limit[0] * 1e3:g} mrad, "
                           f"{limit[1] * 1e3:g} mm): something else varies between stations "
                           "(the board or camera moved, a TCP reported for the flange, poses read before the arm "
                           "settled)")
    arm = result.get("arm_error") or {}
    after = arm.get("robot_noise_after")
    scale_off = bool((result.get("scale") or {}).get("off"))
    if after and not arm.get("used") and not scale_off:  # an off scale is named below, and explains the noise
        # the answer is the plain solve, whose estimated noise took in what varies; the arm error's own
        # fit says how well an arm with its kinematic error modelled repeats on these stations
        rotation, translation = after["rotation_rad"], after["translation_m"]
        limit = CORRECTED_ROBOT_NOISE_LIMIT
        if rotation > limit[0] or translation > limit[1]:
            reasons.append(f"with the arm's kinematic error modelled, the robot noise these stations need "
                           f"({rotation * 1e3:.2f} mrad, {translation * 1e3:.2f} mm RMS) is more than an arm repeats "
                           f"to ({limit[0] * 1e3:g} mrad, {limit[1] * 1e3:g} mm): something else varies between "
                           "stations (the board or camera moved, poses read before the arm settled)")
    return reasons


def final_verdict(result: dict, next_commands: list[str] | None = None) -> dict:
    """``{"word": PASS | CHECK | FAIL, "reasons": [...], "line": ...}`` for a result dict (the keys of
    ``result.json``); ``next_commands`` end the line (e.g. ``hecal report DIR``)."""
    reasons, word = [], PASS
    consistency = (result.get("verification") or {}).get("consistency")
    if consistency:
        ratio = consistency["ratio"]
        held = (f"held-out stations {consistency['rms_rotation_mrad']:.2f} mrad, "
                f"{consistency['rms_translation_mm']:.2f} mm against {consistency['predicted_rms_rotation_mrad']:.2f} "
                f"mrad, {consistency['predicted_rms_translation_mm']:.2f} mm predicted (ratio {ratio:.2f}, "
                f"p = {consistency['p_value']:.2g})")
        if consistency["verdict"] == "fail":
            word = FAIL
            reasons.append(held + ": far worse than the error model allows")
        elif consistency["verdict"] == "check":
            word = CHECK
            reasons.append(held + f": worse than the error model allows at {consistency['alpha']:.0%} false alarms")
        else:
            reasons.append(held)
    else:
        word = CHECK
        error = (result.get("verification") or {}).get("error", "no held-out check was made")
        reasons.append(f"not verified: {error}")
    noise_reasons = robot_noise_reasons(result)
    if noise_reasons:
        word = FAIL if word == FAIL else CHECK
        reasons.extend(noise_reasons)
        focal = result.get("focal_test") or {}
        if focal.get("explains"):  # the evidence names the cause: another focal length closes the loops
            reasons.append(focal["line"])
    tcp = result.get("tcp_in_poses")
    if tcp:  # X is right, but relative to a frame the forms do not name
        word = FAIL if word == FAIL else CHECK
        reasons.append(tcp["line"])
    scale = result.get("scale")
    if scale:
        if scale["off"]:
            word = FAIL if word == FAIL else CHECK
        reasons.append(scale["line"])
    line = f"{word}: " + "; ".join(reasons)
    if next_commands:
        line += "; next: " + ", ".join(next_commands)
    return {"word": word, "reasons": reasons, "line": line}
