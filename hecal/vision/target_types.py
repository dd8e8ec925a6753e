"""The kinds of calibration target and their origins (:class:`hecal.vision.targets.TargetSpec`): plain
strings, importable without OpenCV (the command line's choices)."""

TARGET_TYPES = ("charuco", "chessboard", "circles", "asymmetric-circles", "aruco-grid", "apriltag-grid")
ORIGINS = ("corner", "center")
