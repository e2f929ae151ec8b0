"""The PlaCo baseline: interface, q/v mapping to PlaCo's model, collision model, that it turns the base, and
that it servos the image (the shipped scenario's bounds, lost features, the feed-forward, recording and replay)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from app.cli import main
from app.config.controller import ControllerSettings
from app.config.errors import ConfigError, Refusal
from app.config.robot import CapsuleSpec
from app.config.scenario import load_scenario
from app.control.placo_baseline import PlacoBaselineController
from app.control.tasks.visual_servoing import interaction_matrix
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel
from app.record.mcap_file import read_recording
from app.runner.run import ScenarioRunner
from app.sim.kinematic import KinematicSimulation
from app.sim.world import BoardWorld

VS_SCENARIO = "scenarios/g1_vs_pan25_tilt10.toml"


def _hand_capsules(robot: RobotModel) -> tuple[tuple[CapsuleSpec, ...], tuple[tuple[str, str], ...]]:
    """A few capsules for when the robot config lists none: shins, thighs, hands and torso."""
    m = robot.model

    def child(joint: str) -> np.ndarray:
        return np.array(m.jointPlacements[m.getJointId(joint)].translation)

    specs = [CapsuleSpec("torso", "torso_link", np.array([0.0, 0.0, 0.12]), np.array([0.0, 0.0, 0.35]), 0.1)]
    for s in ("left", "right"):
        specs += [
            CapsuleSpec(f"{s}_thigh", f"{s}_hip_yaw_link", np.zeros(3), child(f"{s}_knee_joint"), 0.06),
            CapsuleSpec(f"{s}_shin", f"{s}_knee_link", np.zeros(3), child(f"{s}_ankle_pitch_joint"), 0.05),
            CapsuleSpec(f"{s}_hand", f"{s}_wrist_yaw_link", np.zeros(3), np.array([0.08, 0.0, 0.0]), 0.04),
        ]
    pairs = [("left_shin", "right_shin"), ("left_thigh", "right_thigh"), ("left_hand", "right_hand")]
    for s in ("left", "right"):
        pairs += [(f"{s}_hand", "torso"), (f"{s}_hand", f"{s}_thigh"), (f"{s}_shin", "torso"), (f"{s}_thigh", "torso")]
    return tuple(specs), tuple(pairs)


def _capsules(robot: RobotModel) -> CapsuleSet:
    cfg = robot.config
    if cfg.capsules and cfg.pairs:
        return CapsuleSet(robot.model, cfg.capsules, cfg.pairs)
    specs, pairs = _hand_capsules(robot)
    return CapsuleSet(robot.model, specs, pairs)


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def capsules(robot) -> CapsuleSet:
    return _capsules(robot)


@pytest.fixture()
def controller(robot, capsules) -> PlacoBaselineController:
    return PlacoBaselineController(robot, capsules, ControllerSettings())


def _random_q(robot: RobotModel, rng: np.random.Generator) -> np.ndarray:
    lim = robot.limits
    q = robot.q_d.copy()
    q[:3] = rng.uniform(-1.0, 1.0, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(lim.q_lower, lim.q_upper)
    return q


def _Rz(angle: float) -> np.ndarray:
    return pin.rpy.rpyToMatrix(0.0, 0.0, angle)


def test_at_rest_after_reset(controller, robot):
    q = robot.q_d.copy()
    controller.reset(q)
    res = controller.step(q)
    assert res.status == "ok"
    assert np.max(np.abs(res.v)) < 1e-9
    assert res.task_error < 1e-12
    assert res.v.shape == (robot.nv,)
    assert "qp" in res.timing and res.timing["qp"] > 0.0


def test_yaw_target_reduces_error(controller, robot):
    dt = controller.settings.dt
    sim = KinematicSimulation(robot)
    q = robot.q_d.copy()
    controller.reset(q)
    R0 = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    controller.set_orientation_target(R0 @ _Rz(np.radians(30.0)))
    first = controller.step(q)
    assert first.task_error == pytest.approx(np.radians(30.0), abs=1e-9)
    res = first
    for _ in range(200):  # 2 s
        res = controller.step(q)
        assert res.status != "qp_failed"
        assert res.momentum_residual < 1e-8
        assert np.all(np.abs(res.v[6:]) <= robot.limits.v_max + 1e-9)
        q, _ = sim.step(q, res.v, dt)
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    final = np.linalg.norm(pin.log3(R.T @ controller.R_des))
    assert final < 0.3 * first.task_error  # a gain of 1/s leaves exp(-2) ~ 0.14 after 2 s
    lim = robot.limits
    assert np.all(q[7:] >= lim.q_lower - 1e-9) and np.all(q[7:] <= lim.q_upper + 1e-9)


def test_q_v_mapping_matches_pinocchio(controller, robot):
    """Frame poses and frame velocities agree between PlaCo's model and RobotModel's for random q and v."""
    rng = np.random.default_rng(3)
    m, d = robot.model, robot.model.createData()
    w = controller.wrapper
    for _ in range(3):
        q = _random_q(robot, rng)
        v = rng.normal(size=robot.nv)
        q_placo = controller.to_placo_q(q)
        np.testing.assert_array_equal(controller.from_placo_q(q_placo), q)
        np.testing.assert_array_equal(controller.from_placo_v(controller.to_placo_v(v)), v)

        w.state.q[:] = q_placo
        w.update_kinematics()
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        checked = 0
        for fid, frame in enumerate(m.frames):
            if not w.model.existFrame(frame.name):
                continue  # frames RobotModel adds (the optical camera frame)
            T = w.get_T_world_frame(frame.name)
            np.testing.assert_allclose(T[:3, :3], d.oMf[fid].rotation, atol=1e-12)
            np.testing.assert_allclose(T[:3, 3], d.oMf[fid].translation, atol=1e-12)
            J_placo = w.frame_jacobian(frame.name, "local_world_aligned")
            J_pin = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J_placo @ controller.to_placo_v(v), J_pin @ v, atol=1e-10)
            checked += 1
        assert checked > robot.n

        # Base velocity convention: integrating PlaCo's dq gives Pinocchio's integrate(q, v dt).
        dt = 0.01
        w.state.qd[:] = controller.to_placo_v(v)
        w.state.qdd[:] = 0.0
        w.integrate(dt)
        np.testing.assert_allclose(controller.from_placo_q(w.state.q), pin.integrate(m, q, v * dt), atol=1e-12)


def test_collision_model_is_the_capsule_set(controller, capsules, robot):
    w = controller.wrapper
    assert w.collision_model.ngeoms == len(capsules)
    assert len(w.collision_model.collisionPairs) == len(capsules.pairs)
    rng = np.random.default_rng(5)
    d = robot.model.createData()
    for q in (robot.q_d, _random_q(robot, rng)):
        w.state.q[:] = controller.to_placo_q(q)
        w.update_kinematics()
        placo_d = np.array([x.min_distance for x in w.distances()])
        pin.framesForwardKinematics(robot.model, d, q)
        a, b = capsules.world_segments(d)
        ours = capsules.distances(a, b).d
        positive = ours > 1e-4  # coal's penetration depth is not the segment distance
        np.testing.assert_allclose(placo_d[positive], ours[positive], atol=1e-6)


def test_mode_and_gains(controller, robot):
    with pytest.raises(ValueError, match="reorient"):
        controller.set_mode("reorient", robot.q_d)
    with pytest.raises(ValueError):
        PlacoBaselineController(robot, controller.capsules, ControllerSettings(), mode="reorient")
    controller.set_mode("visual_servoing", robot.q_d)
    assert controller.mode == "visual_servoing"
    controller.set_mode("base_orientation", robot.q_d)
    controller.set_gains(lambda_=2.0, k_posture=0.5, k_orientation=2.0, d_s=0.02)
    assert controller.k_orientation == 2.0 and controller.k_posture == 0.5 and controller.lambda_ == 2.0
    assert controller._collisions.self_collisions_margin == 0.02 and controller.collision.d_s == 0.02
    with pytest.raises(Refusal, match="lambda"):
        controller.set_gains(lambda_=-1.0, k_posture=3.0)
    assert controller.lambda_ == 2.0 and controller.k_posture == 0.5, "a refused set changes nothing"


def test_scenarios_choose_placo_in_both_modes_but_not_reorient():
    assert load_scenario(VS_SCENARIO, ['controller="placo"']).controller == "placo"
    with pytest.raises(ConfigError, match="controller"):
        load_scenario("scenarios/g1_reorient_pitch_180.toml", ['controller="placo"'])


def test_locked_joint_is_masked(robot):
    """A joint locked in RobotModel (reduced model) stays fixed in PlaCo's full model, and poses still agree."""
    cfg = dataclasses.replace(robot.config, locked_joints=("left_wrist_yaw_joint", "right_wrist_yaw_joint"))
    reduced = RobotModel(cfg)
    ctrl = PlacoBaselineController(reduced, _capsules(reduced), ControllerSettings())
    assert sorted(ctrl.locked) == ["left_wrist_yaw_joint", "right_wrist_yaw_joint"]
    q = reduced.q_d.copy()
    ctrl.reset(q)
    ctrl.set_orientation_target(ctrl.R_des @ _Rz(np.radians(20.0)))
    res = ctrl.step(q)
    assert res.status == "ok" and res.v.shape == (reduced.nv,)
    assert np.linalg.norm(res.v[3:6]) > 0.1
    d = reduced.model.createData()
    pin.framesForwardKinematics(reduced.model, d, q)
    fid = reduced.model.getFrameId("left_rubber_hand")
    np.testing.assert_allclose(ctrl.wrapper.get_T_world_frame("left_rubber_hand")[:3, 3], d.oMf[fid].translation,
                               atol=1e-12)


# --- visual servoing ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vs_run():
    """The shipped pan 25 + tilt 10 scenario with PlaCo, to its end (15 s simulated; ~2 s here)."""
    return ScenarioRunner(load_scenario(VS_SCENARIO, ['controller="placo"'])).run()


def test_vs_reduces_the_feature_error_below_1e2_within_the_scenario(vs_run):
    err, s = vs_run.arrays["error"], vs_run.summary
    assert s["controller"] == "placo" and s["mode"] == "visual_servoing"
    assert err[0] == pytest.approx(s["initial_feature_error"]) and err[0] > 0.5
    assert err[300] < 0.2 * err[0], "within 3 s"
    assert s["final_feature_error"] < 1e-2
    assert np.all(err[-200:] < 1e-2), "and stays there"


def test_vs_momentum_capsule_and_limit_bounds(vs_run):
    s = vs_run.summary
    assert s["max_integrated_angular_momentum"] <= 1e-6 and s["max_integrated_linear_momentum"] <= 1e-6
    assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3
    assert s["joint_limit_violations"] == s["velocity_limit_violations"] == s["acceleration_limit_violations"] == 0
    assert s["qp_failures"] == 0 and s["max_velocity_reversals_per_s"] < 5.0


def _board_features(robot: RobotModel, q: np.ndarray) -> FeatureMeasurement:
    return BoardWorld(robot, 1.5, 0.5, robot.q_d).features(q)


def test_vs_lost_features_brake_to_rest(controller, robot):
    q = robot.q_d.copy()
    f = _board_features(robot, q)
    controller.set_mode("visual_servoing", q, f)
    controller.set_feature_target(f.s + 0.02)
    moving = controller.step(q, f)
    assert moving.status == "ok" and moving.features_visible and np.abs(moving.v[6:]).max() > 1e-3
    lost = FeatureMeasurement(f.s, f.Z, np.array([True, False, True, True]))
    res = controller.step(q, lost)
    assert res.status == "hold" and not res.features_visible
    step = robot.limits.a_max * controller.dt
    np.testing.assert_allclose(np.abs(res.v[6:]), np.maximum(np.abs(moving.v[6:]) - step, 0.0), atol=1e-12)
    assert res.momentum_residual < 1e-10
    assert res.task_error == pytest.approx(np.linalg.norm(0.02 * np.ones((4, 2))))


def test_vs_at_rest_and_feed_forward(controller, robot):
    """Zero error and no target motion: nothing moves; a moving target's `s_dot_d` alone drives the image."""
    q = robot.q_d.copy()
    f = _board_features(robot, q)
    controller.set_mode("visual_servoing", q, f)
    res = controller.step(q, f)
    assert res.status == "ok" and np.abs(res.v).max() < 1e-9 and res.task_error == 0.0
    L = interaction_matrix(f.s, f.Z)
    s_dot_d = (L @ np.array([0.0, 0.0, 0.0, 0.0, 0.02, 0.0])).reshape(-1, 2)  # the camera panning at 0.02 rad/s
    controller.reset(q, f)
    controller.set_feature_target(f.s, s_dot_d)
    v = controller.step(q, f).v
    d = robot.model.createData()
    pin.computeJointJacobians(robot.model, d, q)
    pin.updateFramePlacements(robot.model, d)
    J_cam = pin.getFrameJacobian(robot.model, d, robot.camera_frame_id, pin.LOCAL)
    rate = L @ J_cam @ v
    assert np.linalg.norm(rate - s_dot_d.ravel()) < 0.02 * np.linalg.norm(s_dot_d)
    with pytest.raises(Refusal, match="velocities"):
        controller.set_feature_target(f.s, s_dot_d[:3])


def test_vs_in_the_dynamic_simulation():
    """MuJoCo's servos under PlaCo's commands: the image error falls, the momentum stays (0.5 s)."""
    sc = load_scenario("scenarios/g1_vs_pan25_tilt10_rendered.toml",
                       ['controller="placo"', 'features="projected"', "duration_s=0.5"])
    s = ScenarioRunner(sc).run().summary
    assert s["sim"] == "dynamic" and s["final_feature_error"] < 0.75 * s["initial_feature_error"]
    assert s["qp_failures"] == 0 and s["dynamic_angular_momentum_drift"] < 1e-6


def test_vs_recording_replays_bit_for_bit(tmp_path, capsys):
    path = tmp_path / "placo_vs.mcap"
    assert main(["run", VS_SCENARIO, "--out", str(tmp_path / "out"), "--quiet", "--set", 'controller="placo"',
                 "--set", "duration_s=0.5", "--record", str(path)]) == 0
    rec = read_recording(path)
    assert rec.metadata["scenario_data"]["controller"] == "placo" and len(rec.steps) == 50
    capsys.readouterr()
    assert main(["replay", str(path), "--verify"]) == 0
    assert "identical: 50 steps" in capsys.readouterr().out
