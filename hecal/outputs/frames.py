"""The default tf frame names of the ready-to-paste forms (:mod:`hecal.outputs.forms`): plain strings,
importable without numpy (the command line's defaults)."""

DEFAULT_BASE_FRAME = "base_link"
DEFAULT_FLANGE_FRAME = "tool0"
DEFAULT_CAMERA_FRAME = "camera_optical_frame"
