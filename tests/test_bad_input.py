"""Bad scenarios, unknown robots and features outside the image: a clear error naming the key, exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from app.config.errors import ConfigError
from app.config.robot import load_robot_config
from app.config.scenario import load_scenario
from app.runner.run import ScenarioRunner
from tests.conftest import SCENARIOS

BASE = """
robot = "g1"
mode = "base_orientation"
duration_s = 1.0
[target]
base_rpy_deg = [0, 0, 45]
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text, key",
    [
        (BASE.replace("duration_s = 1.0", "duration_s = -1"), "duration_s"),
        (BASE.replace("duration_s = 1.0", 'duration_s = "long"'), "duration_s"),
        (BASE.replace('mode = "base_orientation"', 'mode = "dance"'), "mode"),
        (BASE.replace("[0, 0, 45]", "[0, 45]"), "target.base_rpy_deg"),
        (BASE.replace("[0, 0, 45]", '[0, 0, "x"]'), "target.base_rpy_deg[2]"),
        (BASE + "lamda = 2\n", "target.lamda"),
        (BASE.replace("duration_s = 1.0", "duration_s = 1.0\nlamda = 2"), "lamda"),
        (BASE.replace("duration_s = 1.0", "duration_s = 1.0\nd_s = 0.2\nd_activation = 0.1"), "d_activation"),
        (BASE.replace('mode = "base_orientation"', 'mode = "visual_servoing"'), "target.desired_camera_rpy_deg"),
        (BASE.replace('[target]', '[[changes]]\nat_s = 5.0\nbase_rpy_deg = [0, 0, 1]\n[target]'), "changes[0].at_s"),
        (BASE.replace('[target]', '[[changes]]\nat_s = 1.0\nbase_rpy_deg = [0, 0, 1]\n[target]'), "changes[0].at_s"),
        (BASE.replace('[target]', '[[changes]]\nat_s = 0.5\nbase_rpy_deg = [0, 0, 1]\n[[changes]]\nat_s = 0.501\n'
                      'base_rpy_deg = [0, 0, 2]\n[target]'), "changes[1].at_s"),
        (BASE.replace("duration_s = 1.0", "duration_s = 0.001"), "duration_s"),
        (BASE.replace("duration_s = 1.0", "duration_s = 1.0\nmu = 1e300"), "mu"),
        (BASE.replace('mode = "base_orientation"', 'mode = "reorient"').replace(
            "base_rpy_deg = [0, 0, 45]", "desired_camera_rpy_deg = [0, 0, 5]"), "target.desired_camera_rpy_deg"),
        (BASE.replace("duration_s = 1.0", "duration_s = 1.0\nboard_distance_m = 0.01"), "board_distance_m"),
        (BASE.replace("duration_s = 1.0", "duration_s = 1.0\nboard_size_m = 0.3") + "[board]\nsize_m = 0.3\n",
         "board_size_m"),
    ],
)
def test_bad_scenario_names_the_key(tmp_path, text, key):
    with pytest.raises(ConfigError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.key == key
    assert key in str(info.value)


def test_board_keys_at_the_top_level_are_the_board_table_keys(tmp_path):
    top = load_scenario(write(tmp_path, BASE.replace("duration_s = 1.0", "duration_s = 1.0\nboard_distance_m = 1.3\n"
                                                     "board_size_m = 0.4"), "top.toml"))
    table = load_scenario(write(tmp_path, BASE + "[board]\ndistance_m = 1.3\nsize_m = 0.4\n", "table.toml"))
    assert top.board == table.board and top.board.distance_m == 1.3 and top.board.size_m == 0.4


def test_unknown_solver_is_refused_before_running(tmp_path, g1):
    sc = load_scenario(write(tmp_path, BASE.replace("duration_s = 1.0", 'duration_s = 1.0\nsolver = "nope"')))
    with pytest.raises(ConfigError, match=r"unknown QP back-end 'nope' \(installed: daqp") as info:
        ScenarioRunner(sc, robot=g1)
    assert info.value.key == "solver"


def test_a_bad_override_names_set_not_the_file(tmp_path):
    path = write(tmp_path, BASE)
    with pytest.raises(ConfigError) as info:
        load_scenario(path, ["duration_s=abc"])
    assert str(info.value) == "--set: duration_s: expected a number, got 'abc'"
    with pytest.raises(ConfigError, match="expected key=value"):
        load_scenario(path, ["=5"])
    with pytest.raises(ConfigError, match=r"--set: target\.base_rpy_deg\[1\]: must be finite"):
        load_scenario(path, ["target.base_rpy_deg=[0, nan, 0]"])


def test_malformed_toml_names_the_file(tmp_path):
    path = write(tmp_path, "robot = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(path)


def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown robot 'atlas' \(known: g1, talos\)"):
        load_robot_config("atlas")


def test_features_outside_the_image_are_refused(g1, tmp_path):
    sc = load_scenario(SCENARIOS / "g1_vs_pan25_tilt10.toml", ["target.desired_camera_rpy_deg=[0, -40, 0]"])
    with pytest.raises(ConfigError, match="outside the 320 x 240 image") as info:
        ScenarioRunner(sc, robot=g1)
    assert info.value.key == "target.desired_camera_rpy_deg"
    text = BASE.replace('mode = "base_orientation"', 'mode = "visual_servoing"').replace(
        "base_rpy_deg = [0, 0, 45]", "desired_image_points = [[0.9, 0], [1, 0], [1, 0.1], [0.9, 0.1]]")
    with pytest.raises(ConfigError, match="outside") as info:
        ScenarioRunner(load_scenario(write(tmp_path, text)), robot=g1)
    assert info.value.key == "target.desired_image_points"


def test_cli_exits_2_and_writes_nothing(tmp_path):
    bad = write(tmp_path, BASE.replace("[0, 0, 45]", "[0, 45]"))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(bad), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "target.base_rpy_deg: expected 3 numbers" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(SCENARIOS / "g1_yaw_90.toml"), "--out",
                           str(out), "--set", 'robot="atlas"'], capture_output=True, text=True)
    assert proc.returncode == 2 and "unknown robot 'atlas'" in proc.stderr
    assert not out.exists()
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(SCENARIOS / "g1_yaw_90.toml"), "--out",
                           str(blocker / "out"), "--set", "duration_s=0.02", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2 and "cannot write" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("args, word", [(["--seeds", "0"], "--seeds"), (["--d-s", "-1"], "--d-s"),
                                        (["--iterations", "0"], "--iterations")])
def test_gaits_refuses_bad_options_by_name(args, word):
    proc = subprocess.run([sys.executable, "-m", "app.cli", "gaits", "g1", "--dry-run", *args], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and word in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-500:]


def test_a_port_in_use_is_refused_but_a_just_stopped_server_is_not_in_the_way():
    """A listener on the port is an error naming --port; connections of a server just stopped (TIME_WAIT, a
    minute long) are not: the app restarts on its port at once."""
    import socket

    from app.ui.serve import check_port_free as _check_port_free

    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    port = listener.getsockname()[1]
    with pytest.raises(ConfigError, match="--port"):
        _check_port_free("127.0.0.1", port)
    client = socket.create_connection(("127.0.0.1", port))
    served, _ = listener.accept()
    served.close()  # the server side closes first: its end lingers in TIME_WAIT
    client.close()
    listener.close()
    _check_port_free("127.0.0.1", port)


def test_bench_set_is_checked_before_anything_runs():
    proc = subprocess.run([sys.executable, "-m", "app.cli", "bench", "--loop", "--set", 'core="nope"'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--set: core: 'nope' is not one of compiled, python" in proc.stderr, proc.stderr
