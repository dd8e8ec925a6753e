"""Real hardware adapters (installed as ``hecal.drivers``); each imports its SDK lazily."""
