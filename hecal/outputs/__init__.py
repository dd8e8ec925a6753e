"""Outputs: ready-to-paste forms, the report, printed targets."""
