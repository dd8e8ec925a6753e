"""Calibration: the calibrate() front, motion analysis, solvers, uncertainty, verification, pixel refinement,
pose-pair files.
"""
