"""The gait library: each stored loop respects its limits and keeps every capsule pair apart along the whole loop
at its stored period, and turns the base by what the file says."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from app.config.errors import ConfigError
from app.gaits.library import gait_joints, load_library
from app.gaits.loop import Holonomy
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel

ROBOTS = ("g1", "talos")


@pytest.fixture(scope="module", params=ROBOTS)
def robot_and_gaits(request):
    robot = RobotModel.load(request.param)
    return robot, load_library(robot)


def test_every_axis_and_direction_has_a_gait(robot_and_gaits):
    _, gaits = robot_and_gaits
    assert sorted((g.axis, g.direction) for g in gaits) == [(a, d) for a in range(3) for d in (-1, 1)]
    for g in gaits:
        assert g.direction * g.rotation[g.axis] > np.radians(5.0), g.name  # turns the right way, measurably


def test_the_gait_joints_are_joints_of_the_robot():
    """`orbit-teleop gaits` refuses, by the key `gaits.joints`, a robot.toml whose [gaits] names no joint or one the
    model does not have, before any search."""
    robot = RobotModel.load("g1")
    assert gait_joints(robot) == robot.config.gait_joints
    for joints, message in (((), "g1's robot.toml names no joints for its gaits"),
                            (("left_knee_joint", "left_tail_joint"), "no joint named 'left_tail_joint' in g1")):
        named = SimpleNamespace(config=dataclasses.replace(robot.config, gait_joints=joints),
                                joint_names=robot.joint_names)
        with pytest.raises(ConfigError, match=message) as error:
            gait_joints(named)
        assert error.value.key == "gaits.joints"


def test_every_gait_respects_limits_and_distances_along_the_loop(robot_and_gaits):
    robot, gaits = robot_and_gaits
    lim = robot.limits
    capsules = CapsuleSet(robot.model, robot.config.capsules, non_adjacent_pairs(robot))
    data = robot.model.createData()
    q = robot.q_d.copy()
    d_s = 0.03
    for g in gaits:
        w = 2.0 * np.pi / g.period
        phis = np.linspace(0.0, 2.0 * np.pi, 721)
        joints = np.array([g.q(p) for p in phis])
        speeds = np.array([g.dq(p) * w for p in phis])
        accels = np.array([g.ddq(p) * w**2 for p in phis])
        assert np.all(joints >= lim.q_lower - 1e-9) and np.all(joints <= lim.q_upper + 1e-9), g.name
        assert np.all(np.abs(speeds) <= lim.v_max + 1e-9), g.name
        assert np.all(np.abs(accels) <= lim.a_max + 1e-9), g.name
        np.testing.assert_allclose(joints[0], joints[-1], atol=1e-12)  # closed
        distances = []
        for posture in joints:
            q[7:] = posture
            pin.forwardKinematics(robot.model, data, q)
            a, b = capsules.world_segments(data)
            distances.append(capsules.distances(a, b).d.min())
        assert min(distances) >= d_s, (g.name, min(distances))
        assert min(distances) == pytest.approx(g.min_distance, abs=2e-3)


def test_the_stored_rotation_is_the_loops_holonomy(robot_and_gaits):
    robot, gaits = robot_and_gaits
    fine = Holonomy(robot, steps=1024)
    for g in gaits:
        np.testing.assert_allclose(fine.rotation(g.q), g.rotation, atol=np.radians(0.01), err_msg=g.name)


@pytest.mark.parametrize("target", ["g1_reorient_pitch_180", "g1_reorient_roll_180", "g1_reorient_yaw_360",
                                    "g1_reorient_combined"])
def test_reorientation_in_the_dynamic_simulation(target):
    """Closed loop on the simulator's state: the strokes turn the physical robot too."""
    from app.config.scenario import load_scenario
    from app.runner.run import ScenarioRunner
    from tests.conftest import SCENARIOS

    scenario = load_scenario(SCENARIOS / f"{target}.toml", ['sim="dynamic"', "duration_s=12"])
    s = ScenarioRunner(scenario).run().summary
    assert s["final_orientation_error_deg"] < 2.0  # within 12 s of simulated time, from rest
    assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3
    assert s["dynamic_linear_momentum_drift"] < 1e-6 and s["dynamic_angular_momentum_drift"] < 1e-6
    assert s["joint_limit_violations"] == 0 and s["qp_failures"] == 0
