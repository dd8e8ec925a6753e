"""Verification of a recorded session folder (read-only), as ``hecal verify DIR`` runs it."""

from __future__ import annotations

from hecal.acquisition.session import Session
from hecal.calibration.verify import Verification, verify_pose_pairs


def verify_session(directory, method: str | None = None, sigma=None, **options) -> Verification:
    """:func:`verify_pose_pairs` on a session folder (read-only): its ok stations, detections and intrinsics."""

    with Session.open(directory, readonly=True) as session:
        meta = session.metadata
        pairs = session.pose_pairs()
        detections = session.detections() if "target" in meta else None
        camera = session.intrinsics() if detections is not None else None
    if camera is None:
        detections = None
    return verify_pose_pairs(pairs, meta["setup"], method or meta.get("method", "ml"), sigma, detections, camera,
                             **options)
