"""Vision: target specs and drawing, detection, PnP pose and quality, the camera model and intrinsics files, per-
frame measurement.
"""
