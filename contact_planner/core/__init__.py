"""Values every layer shares: the robot model and its file, shape paths, displacements, gaits, the cache."""
