"""Plan requests and the planners: gains tables, the fast planner, the true-model planner, free paths,
the gait library, the planner pool."""
