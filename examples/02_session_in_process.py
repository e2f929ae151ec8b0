"""A teleoperation session stepped in this process, with the commands a browser would send: no loop, no clock.

    python examples/02_session_in_process.py [steps]
"""

import sys

import numpy as np

from app.server import commands as cmd
from app.server.session import TeleopSession, default_scenario

steps = int(sys.argv[1]) if len(sys.argv) > 1 else 400
session = TeleopSession(default_scenario("g1"))  # paused at q_d, at rest, goals where the robot is
print(session.apply(cmd.SetOrientationTarget((0.0, np.radians(20.0), np.radians(30.0)))))
print(session.apply(cmd.Start()))
for _ in range(steps):
    session.advance()  # one control step: the target ramps toward the goal, the controller tracks it
snap = session.snapshot()
print(f"t = {snap.t:.2f} s: {np.degrees(snap.orientation_error):.2f} deg to the goal, QP {snap.qp_status}, "
      f"min capsule distance {1e3 * snap.min_distance:.1f} mm")
print(session.apply(cmd.Stop()))  # decelerate to rest within the limits
while session.run_state != "paused":
    session.advance()
print(f"at rest at t = {session.t:.2f} s: {session.message}")
