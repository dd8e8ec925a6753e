"""Acquisition: driver base classes and the URI registry, session folders, the acquisition loop."""
