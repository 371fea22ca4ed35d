"""The robot's physics as the planner models it: kinematics, ground reaction (rft), the connection atlas
and its potentials, static loads, the quasi-static simulation and the per-segment SE(2) elements."""
