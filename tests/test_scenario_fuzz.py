"""Every numeric scenario key given NaN, +-inf, +-1e308, 0, a negative value, a string and a list: refused with a
ConfigError naming the key, or accepted and then run (10 steps) without any other error; through the CLI the same
cases exit 0 or 2 within 5 s of CPU time (a loaded machine stretches the wall clock, not the work) and write
nothing on exit 2."""

from __future__ import annotations

import copy
import dataclasses
import math
import random
import resource
import subprocess
import sys

import numpy as np
import pytest

from app.config.errors import ConfigError
from app.config.scenario import parse_scenario
from app.runner.run import ScenarioRunner
from tests.conftest import SCENARIOS

ORIENTATION = {
    "robot": "g1", "mode": "base_orientation", "duration_s": 1.0, "dt": 0.01, "lambda": 1.0, "k_posture": 1.0,
    "k_orientation": 1.0, "eps": 1e-3, "mu": 0.05, "mu_posture": 5.0, "eps_primary": 1e-4, "d_s": 0.03,
    "d_activation": 0.15, "xi": 0.5, "brake_fraction": 0.25, "image_margin_px": 10.0, "physics_dt": 1e-3,
    "target": {"base_rpy_deg": [0.0, 0.0, 45.0]},
    "changes": [{"at_s": 0.05, "base_rpy_deg": [0.0, 20.0, 0.0]}],
}
VISUAL = {
    "robot": "g1", "mode": "visual_servoing", "duration_s": 1.0, "camera_hz": 15.0, "image_margin_px": 10.0,
    "board": {"distance_m": 1.5, "size_m": 0.3, "marker_radius_m": 0.03},
    "target": {"desired_camera_rpy_deg": [10.0, -25.0, 0.0]},
    "changes": [{"at_s": 0.05, "desired_image_points": [[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]}],
}
VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -1.0, "x", [1.0]]


def numeric_paths(node, path=()):
    """Paths (keys and list indices) of every number in a scenario table."""
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return [path] if isinstance(node, (int, float)) and not isinstance(node, bool) else []
    return [p for k, child in items for p in numeric_paths(child, (*path, k))]


def with_value(base: dict, path: tuple, value) -> dict:
    data = copy.deepcopy(base)
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return data


def key_name(path: tuple) -> str:
    """The dotted key an error must name: `changes[0].at_s`, `target.base_rpy_deg[2]`."""
    out = ""
    for k in path:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else k)
    return out


CASES = [(name, path, value) for name, base in (("orientation", ORIENTATION), ("visual", VISUAL))
         for path in numeric_paths(base) for value in VALUES]


def _label(case) -> str:
    name, path, value = case
    return f"{name}:{key_name(path)}={value!r}"


def test_the_fuzz_covers_every_numeric_key():
    keys = {key_name(p) for _, p, _ in CASES}
    assert {"duration_s", "dt", "d_s", "xi", "physics_dt", "image_margin_px", "camera_hz", "board.size_m",
            "board.marker_radius_m", "target.base_rpy_deg[2]", "target.desired_camera_rpy_deg[0]",
            "changes[0].at_s", "changes[0].base_rpy_deg[1]", "changes[0].desired_image_points[3][1]"} <= keys


def _named(error: ConfigError, path: tuple) -> bool:
    """The error names the fuzzed key: its own name, or (for a list entry) the list's."""
    names = [k for k in path if isinstance(k, str)]
    return names[-1] in str(error)


def _check_case(case, robot) -> str:
    """'refused' or 'ran'; any other outcome fails the test."""
    name, path, value = case
    data = with_value(ORIENTATION if name == "orientation" else VISUAL, path, value)
    try:
        scenario = parse_scenario(data, source="fuzz.toml")
        scenario = dataclasses.replace(scenario, duration_s=10 * scenario.dt)
        runner = ScenarioRunner(scenario, robot=robot)
    except ConfigError as e:
        assert _named(e, path), f"{_label(case)}: the error does not name the key: {e}"
        return "refused"
    result = runner.run()
    assert np.isfinite(result.q).all(), _label(case)
    assert result.summary["steps"] == 10
    return "ran"


def test_every_numeric_key_is_refused_by_name_or_runs(g1):
    outcomes = {_label(c): _check_case(c, g1) for c in CASES}
    assert "refused" in outcomes.values() and "ran" in outcomes.values()
    for label in ("orientation:target.base_rpy_deg[2]=1e+308", "visual:target.desired_camera_rpy_deg[0]=1e+308",
                  "orientation:changes[0].base_rpy_deg[1]=-1e+308", "orientation:dt=nan"):
        assert outcomes[label] == "refused", label


@pytest.mark.parametrize("rpy, key", [("[1e308, 0, 0]", "target.base_rpy_deg[0]"),
                                      ("[0, 0, 1e6]", "target.base_rpy_deg[2]"),
                                      ("[0, -360.5, 0]", "target.base_rpy_deg[1]")])
def test_angles_beyond_a_revolution_exit_2_naming_the_key(tmp_path, rpy, key):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(SCENARIOS / "g1_yaw_90.toml"), "--out",
                           str(out), "--set", f"target.base_rpy_deg={rpy}"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and f"{key}: must be" in proc.stderr, proc.stderr
    assert not out.exists()


def _toml(value) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def test_sampled_cases_through_the_cli_exit_0_or_2_within_5_s(tmp_path):
    """20 cases of the orientation base (a 10-step run when accepted), sent as `--set` overrides, one at a time:
    each one's CPU time is the children's rusage that it adds."""
    cases = [c for c in CASES if c[0] == "orientation"]
    sample = random.Random(7).sample(cases, 20)
    top = {k: v for k, v in ORIENTATION.items() if not isinstance(v, (dict, list))}
    base = tmp_path / "base.toml"
    base.write_text("".join(f"{k} = {_toml(v)}\n" for k, v in {**top, "duration_s": 0.1}.items())
                    + "[target]\nbase_rpy_deg = [0.0, 0.0, 45.0]\n"
                    + "[[changes]]\nat_s = 0.05\nbase_rpy_deg = [0.0, 20.0, 0.0]\n")
    codes = set()
    for i, (_, path, value) in enumerate(sample):
        key, out = key_name(path), tmp_path / f"out{i}"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(base), "--out", str(out), "--quiet",
                               "--set", f"{key}={_toml(value)}"], capture_output=True, text=True, timeout=120)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        codes.add(proc.returncode)
        assert proc.returncode in (0, 2) and "Traceback" not in proc.stderr, (key, value, proc.stderr)
        assert cpu_s < 5.0, f"{key}={value!r} took {cpu_s:.1f} s of CPU"
        if proc.returncode == 2:
            assert key.split("[")[0].split(".")[-1] in proc.stderr and not out.exists(), (key, value, proc.stderr)
        else:
            assert (out / "summary.json").exists()
    assert 2 in codes
