"""A scenario run headless from Python: load it (with overrides, as `--set` does), run it, read the figures.

    python examples/01_headless_run.py [duration_s]
"""

import sys

import numpy as np

from app.config.paths import SCENARIOS_DIR
from app.config.scenario import load_scenario
from app.runner.run import ScenarioRunner

duration = sys.argv[1] if len(sys.argv) > 1 else "20"
scenario = load_scenario(SCENARIOS_DIR / "g1_yaw_90.toml", [f"duration_s={duration}"])
result = ScenarioRunner(scenario).run()  # robot, controller, simulation: the scenario's rig, stepped to the end

s = result.summary
print(f"{scenario.name}: {s['initial_orientation_error_deg']:.1f} -> {s['final_orientation_error_deg']:.3f} deg "
      f"in {s['duration_s']:g} s; |h| of a step at most {s['max_integrated_angular_momentum']:.1e} kg m^2/s; "
      f"closest capsules {1e3 * s['min_capsule_distance_all_pairs_m']:.1f} mm (d_s {1e3 * s['safety_margin_m']:.0f})")
# Every step is in the arrays: t, q (Pinocchio order, base quaternion x, y, z, w), v, and the error per step.
yaw_deg = np.degrees(np.unwrap([2 * np.arctan2(q[5], q[6]) for q in result.q]))
print(f"base yaw after {result.t[-1]:.1f} s: {yaw_deg[-1]:.1f} deg over {len(result.t) - 1} control steps")
