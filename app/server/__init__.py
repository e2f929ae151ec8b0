"""The server loop: a teleoperation session (robot, world, controller, simulation) stepped at a fixed rate on
simulation time, in its own process, driven by commands and observed through snapshots. No UI here."""
