"""Simulated cells and synthetic data: real backends for tests and the dry-run (installed as ``hecal.fakes``)."""
