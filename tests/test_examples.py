"""Every script in examples/ runs (briefly) and prints what it promises, so that none rots."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT

EXAMPLES = ROOT / "examples"
RUNS = {  # script: (arguments, a line it must print)
    "01_headless_run.py": (["4"], r"g1_yaw_90: 90\.0 -> \d+\.\d+ deg in 4 s"),
    "02_session_in_process.py": (["100"], r"at rest at t = \d+\.\d+ s: stopped: at rest"),
    "03_loop_driven_by_commands.py": (["4"], r"within 1 deg at t = \d+\.\d+ s; loop period"),
    "04_read_a_recording.py": ([], r"identical: 200 steps, q and v bit for bit"),
    "05_small_sweep.py": ([], r"target roll/pitch/yaw \(.*\) deg: ok"),
}


def test_every_example_is_run_here():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(RUNS)


@pytest.mark.parametrize("name", sorted(RUNS))
def test_the_example_runs(name, tmp_path):
    args, expected = RUNS[name]
    if name in ("04_read_a_recording.py", "05_small_sweep.py"):
        args = [str(tmp_path)]
    done = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert re.search(expected, done.stdout), done.stdout[-3000:]
