"""Reports and text: the paper's reproduction, its figures, model sweeps, the loop's table, gait descriptions."""
