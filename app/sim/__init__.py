"""Simulations of the floating robot: what happens to `q` when the controller commands `v`."""
