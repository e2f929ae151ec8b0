"""Headless running of scenarios: the loop, its metrics and its outputs."""
