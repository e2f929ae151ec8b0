"""Sweeps: every variant of a base scenario (a product of overrides and generated targets), run on Ray."""
