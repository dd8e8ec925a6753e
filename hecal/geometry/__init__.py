"""Geometry: SE(3), screws, motion pairs, the noise model. Imports nothing of hecal but errors."""
