"""The server loop in its own process, at real time, driven by commands from a script (as the browser app drives
it): send commands, wait on conditions of the published snapshots, read the loop's timing.

    python examples/03_loop_driven_by_commands.py [speed]
"""

import sys

import numpy as np

from app.server import commands as cmd
from app.server.loop import LoopProcess, LoopSpec


def main(speed: float) -> None:
    with LoopProcess(LoopSpec(robot="g1", speed=speed)) as loop:  # builds the session in the loop process
        print(loop.request(cmd.SetOrientationTarget((0.0, 0.0, np.radians(15.0)))).message)
        print(loop.request(cmd.Start()).message)
        snap = loop.wait_for(lambda s: s.orientation_error < np.radians(1.0), timeout=120)
        t = snap.timing
        print(f"within 1 deg at t = {snap.t:.2f} s; loop period median {t.period_ms_median:.2f} ms, p99 "
              f"{t.period_ms_p99:.2f} ms, real time x{t.real_time_factor:.2f}")
        print(loop.request(cmd.Stop()).message)
        loop.wait_for(lambda s: s.run_state == "paused", timeout=60)


if __name__ == "__main__":  # the loop process is spawned: the script must be importable without running
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 1.0)
