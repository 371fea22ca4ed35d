"""From a plan to the robot: joint set-point trajectories, the executed cycles, motion-capture
evaluation, the simulated robot."""
