"""Orbit Teleop: whole-body control of a floating humanoid through centroidal momentum conservation."""
