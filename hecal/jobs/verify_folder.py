"""Verification of a recorded session folder (read-only), as ``hecal verify DIR`` runs it."""

from __future__ import annotations

from hecal.acquisition.session import Session
from hecal.calibration.verify import Verification, verify


def verify_session(directory, method: str | None = None, sigma=None, **options) -> Verification:
    """:func:`~hecal.calibration.verify.verify` of a session folder (read-only) about the answer
    ``hecal solve DIR`` gives with the recorded intrinsics (:func:`hecal.jobs.handeye.session_answer`:
    the arm error where held-out prediction chose it, the pixel refinement), so the uncertainty it
    reports is the one ``result.json`` holds (not after ``--refine-intrinsics``, whose answer is
    solved under other intrinsics). With ``sigma`` (a given noise model) the stations are verified as pose
    pairs under it instead (:func:`~hecal.calibration.verify.verify_pose_pairs`)."""
    from hecal.calibration.verify import verify_pose_pairs
    from hecal.jobs.handeye import session_answer, session_method

    with Session.open(directory, readonly=True) as session:
        meta = session.metadata
        method = method or session_method(meta, directory)
        if sigma is not None or "target" not in meta:
            pairs = session.pose_pairs()
            detections = session.detections() if "target" in meta else None
            camera = session.intrinsics() if detections is not None else None
            return verify_pose_pairs(pairs, meta["setup"], method, sigma, detections if camera else None, camera,
                                     **options)
        answer = session_answer(session, method)
    used, pairs = answer.used, answer.pairs
    out = verify(pairs.gripper2base[used], pairs.target2cam[used], meta["setup"], method,
                 station_names=[pairs.station_names[i] for i in used], detections=[answer.detections[i] for i in used],
                 camera=answer.camera, result=answer.result, **options)
    out.rejected = {str(pairs.station_names[i]): reason for i, reason in answer.result.stations_rejected.items()}
    out.warnings = [w for w in answer.result.warnings if w not in out.warnings] + out.warnings
    return out
