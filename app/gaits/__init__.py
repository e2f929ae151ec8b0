"""Cyclic limb gaits: closed joint loops that turn the floating base, found offline and executed closed loop."""
