"""Between processes: the latest-value channel in shared memory (the loop to its UIs, the planner to the loop)."""
