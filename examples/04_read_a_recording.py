"""Record a short headless run to MCAP, then read it back: the metadata, every step, and a re-run that checks it
bit for bit (what `orbit-teleop replay --verify` does).

    python examples/04_read_a_recording.py [directory]
"""

import sys
import tempfile
from pathlib import Path

from app.cli import main
from app.record.mcap_file import read_recording
from app.verify import verify

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="orbit-example-"))
path = out / "pitch.mcap"
main(["run", "scenarios/g1_pitch_90.toml", "--set", "duration_s=2", "--out", str(out / "run"), "--quiet",
      "--record", str(path)])

rec = read_recording(path)
meta = rec.metadata
print(f"{path}: {meta['kind']} {meta.get('scenario_name')} on {meta['robot']}, {len(rec.steps)} steps, "
      f"code {meta['git_revision'][:12]}, complete: {rec.complete}")
last = rec.steps[-1]
print(f"last step {last.step} at t = {last.t:.2f} s: orientation error {last.orientation_error:.4f} rad, "
      f"QP {last.qp_status}, |h| {last.momentum_norm:.1e}")
print(verify(rec).describe())
