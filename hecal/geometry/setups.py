"""The two setups and the names of their frames: plain strings, importable without numpy (the
command line's defaults and choices come from here; :mod:`hecal.geometry.motions` re-exports them)."""

EYE_IN_HAND = "eye-in-hand"
EYE_TO_HAND = "eye-to-hand"
SETUPS = (EYE_IN_HAND, EYE_TO_HAND)

#: Frame names per setup: (X, Y, frame the robot-side motions A are expressed in).
FRAMES = {
    EYE_IN_HAND: ("cam2gripper", "target2base", "gripper"),
    EYE_TO_HAND: ("cam2base", "target2gripper", "base"),
}
