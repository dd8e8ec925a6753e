"""The one final word on a calibration: ``PASS``, ``CHECK`` or ``FAIL``, the figures that earned it and
the next commands.

* ``FAIL``: the held-out stations are predicted far worse than the error model allows
  (:class:`hecal.calibration.consistency.ConsistencyTest` below its ``FAIL_ALPHA``): the answer
  cannot be trusted.
* ``CHECK``: the held-out prediction is worse than the model allows at the test's false-alarm rate
  (``ALPHA``), the camera's and the robot's lengths disagree (:mod:`hecal.calibration.scale`), or no
  held-out check could be made (too few stations): the answer may be right, but look first.
* ``PASS``: none of these.

It reads the ``result.json`` entries (``verification.consistency``, ``scale``), so ``hecal solve``,
``hecal handeye`` and ``hecal report`` say the same word for the same folder.
"""

from __future__ import annotations

PASS, CHECK, FAIL = "PASS", "CHECK", "FAIL"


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
    scale = result.get("scale")
    if scale:
        if scale["off"]:
            word = FAIL if word == FAIL else CHECK
        reasons.append(scale["line"])
    line = f"{word}: " + "; ".join(reasons)
    if next_commands:
        line += "; next: " + ", ".join(next_commands)
    return {"word": word, "reasons": reasons, "line": line}
