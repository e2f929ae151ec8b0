"""A small sweep: three random attitudes of G1 run as Ray tasks (a local instance), then the results table.

    python examples/05_small_sweep.py [directory]

The same as writing the sweep file below and running `orbit-teleop sweep FILE --out DIR`; `--address HOST:PORT`
would send the variants to a running Ray cluster instead.
"""

import sys
import tempfile
from pathlib import Path

from app.cli import main
from app.config.paths import ROOT
from app.sweep.results import read_table

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="orbit-sweep-"))
out.mkdir(parents=True, exist_ok=True)
sweep = out / "three_attitudes.toml"
sweep.write_text(f'scenario = "{ROOT / "sweeps" / "bases" / "g1_base_orientation.toml"}"\n'
                 '[set]\nduration_s = 3.0\n'
                 '[targets]\nsampler = "so3"\ncount = 3\nseed = 7\n')
code = main(["sweep", str(sweep), "--out", str(out / "results"), "--workers", "1"])
for row in read_table(out / "results"):  # results.parquet, one row per variant (results.csv has the same)
    print(f"target roll/pitch/yaw ({row['target_roll_deg']:.0f}, {row['target_pitch_deg']:.0f}, "
          f"{row['target_yaw_deg']:.0f}) deg: {row['status']}, {row['final_orientation_error_deg']:.2f} deg left "
          f"after {row['duration_s']:g} s")
sys.exit(code)
