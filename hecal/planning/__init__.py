"""Planning: plan files, checks and export (plans), station views, the station optimiser."""
