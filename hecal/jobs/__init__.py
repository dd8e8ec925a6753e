"""Jobs: the whole hand-eye job and the solve from recorded images."""
