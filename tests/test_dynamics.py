"""The dynamic simulation (MuJoCo, servo-driven joints) against the kinematic model the controller believes in.

- the MuJoCo model is the Pinocchio model: same forward dynamics, same state, same head camera;
- the servo reference passes through the kinematic model's points;
- closed loop on physics, the shipped scenarios still meet the bounds of the issue;
- open loop (`--compare-dynamics`), physics turns the base as the kinematic model says;
- the new scenario keys are validated and errors name their key.
"""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from app.config.errors import ConfigError
from app.config.scenario import load_scenario
from app.runner.compare import compare_dynamics
from app.runner.run import ScenarioRunner
from app.sim.dynamic import DynamicSimulation
from app.sim.mujoco_model import HEAD_CAMERA, MujocoState, build_model
from app.sim.servo import HermiteReference, JointServo
from tests.conftest import SCENARIOS

ORIENTATION = ("g1_yaw_90", "g1_pitch_90", "g1_roll_90")
VS = "g1_vs_pan25_tilt10"


def random_state(robot, rng: np.random.Generator, speed: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A configuration anywhere in the joint ranges with an arbitrary base pose, and a velocity of all dofs."""
    q = robot.q_d.copy()
    q[:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(robot.limits.q_lower, robot.limits.q_upper)
    return q, speed * rng.normal(size=robot.nv)


@pytest.fixture(scope="module")
def mj(g1):
    model = build_model(g1, 1e-3, meshes=False)
    return model, mujoco.MjData(model), MujocoState(g1, model)


# --- the MuJoCo model is the Pinocchio model ------------------------------------------------------------------------


def test_armature_comes_from_the_robot_config(g1, mj):
    model, _, state = mj
    cfg = g1.config.dynamics
    expected = [cfg.armature.get(name, cfg.default_armature) for name in g1.joint_names]
    np.testing.assert_array_equal(model.dof_armature[state.qvel_joints], expected)
    assert np.all(model.dof_armature[state.qvel_joints] > 0.0)  # else the comparison below would not test it
    np.testing.assert_array_equal(model.dof_armature[:6], 0.0)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(model.opt.gravity, 0.0)
    assert model.opt.timestep == 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_mujoco_forward_dynamics_matches_pinocchio(g1, mj, seed):
    model, data, state = mj
    rng = np.random.default_rng(seed)
    q, v = random_state(g1, rng)
    tau = 5.0 * rng.normal(size=g1.n)

    pin_model = pin.Model(g1.model)
    pin_model.armature[6:] = model.dof_armature[state.qvel_joints]
    pin_model.gravity = pin.Motion.Zero()  # the robot floats: MuJoCo's gravity is 0
    a = pin.aba(pin_model, pin_model.createData(), q, v, np.r_[np.zeros(6), tau])

    state.to_mujoco(q, v, data.qpos, data.qvel)
    data.qfrc_applied[:] = 0.0
    state.joint_vector_to_mujoco(tau, data.qfrc_applied)
    np.testing.assert_array_equal(data.qfrc_applied[:6], 0.0)
    mujoco.mj_forward(model, data)
    qacc = data.qacc

    def rel(x, y):
        return np.linalg.norm(x - y) / np.linalg.norm(y)

    assert rel(qacc[state.qvel_joints], a[6:]) < 1e-9
    assert rel(qacc[3:6], a[3:6]) < 1e-9  # angular, LOCAL in both
    # linear: MuJoCo's is d/dt of the WORLD velocity of the base origin, Pinocchio's the LOCAL spatial acceleration
    R = pin.Quaternion(q[3:7]).matrix()
    assert rel(qacc[:3], R @ (a[:3] + np.cross(v[3:6], v[:3]))) < 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_state_conversion_round_trips(g1, mj, seed):
    model, data, state = mj
    rng = np.random.default_rng(seed)
    q, v = random_state(g1, rng)
    qpos, qvel = np.zeros(model.nq), np.zeros(model.nv)
    state.to_mujoco(q, v, qpos, qvel)
    np.testing.assert_allclose(qpos[3:7], [q[6], q[3], q[4], q[5]])  # wxyz
    np.testing.assert_allclose(qvel[:3], pin.Quaternion(q[3:7]).matrix() @ v[:3], atol=1e-12)  # WORLD
    np.testing.assert_array_equal(qvel[3:6], v[3:6])
    q2, v2 = state.from_mujoco(qpos, qvel)
    np.testing.assert_allclose(q2, q, atol=1e-12)
    np.testing.assert_allclose(v2, v, atol=1e-12)

    # and the other way: MuJoCo's body poses are Pinocchio's joint placements for the converted state
    mujoco.mj_resetData(model, data)
    state.to_mujoco(q, v, data.qpos, data.qvel)
    mujoco.mj_kinematics(model, data)
    pin_data = g1.model.createData()
    pin.forwardKinematics(g1.model, pin_data, q)
    for name in ("pelvis", *g1.joint_names[::5]):
        if name == "pelvis":
            body, oMi = model.body("pelvis").id, pin_data.oMi[1]
        else:
            body, oMi = model.jnt_bodyid[model.joint(name).id], pin_data.oMi[g1.model.getJointId(name)]
        np.testing.assert_allclose(data.xpos[body], oMi.translation, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(data.xmat[body].reshape(3, 3), oMi.rotation, atol=1e-9, err_msg=name)


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_mujoco_head_camera_is_the_pinocchio_camera_frame(g1, mj, seed):
    model, data, state = mj
    if seed is None:
        q, v = g1.q_d.copy(), np.zeros(g1.nv)
    else:
        q, v = random_state(g1, np.random.default_rng(seed))
    state.to_mujoco(q, v, data.qpos, data.qvel)
    mujoco.mj_forward(model, data)
    cam = model.camera(HEAD_CAMERA).id
    pin_data = g1.model.createData()
    pin.framesForwardKinematics(g1.model, pin_data, q)
    oMc = pin_data.oMf[g1.camera_frame_id]
    np.testing.assert_allclose(data.cam_xpos[cam], oMc.translation, atol=1e-9)
    # MuJoCo's camera looks along -z with y up, the optical frame along +z with y down
    np.testing.assert_allclose(data.cam_xmat[cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0]), oMc.rotation, atol=1e-9)
    assert model.cam_fovy[cam] == pytest.approx(np.degrees(g1.camera.vertical_fov))


# --- the servo reference ----------------------------------------------------------------------------------------------


def test_hermite_reference_passes_through_the_kinematic_points():
    rng = np.random.default_rng(7)
    dt = 0.01
    q_start, v_prev, v = rng.normal(size=5), rng.normal(size=5), rng.normal(size=5)
    ref = HermiteReference(q_start)
    ref.next_period(v_prev, dt)
    ref.next_period(v, dt)
    q0 = q_start + v_prev * dt  # where the previous period ended

    q_a, v_a, _ = ref.at(0.0)
    np.testing.assert_allclose(q_a, q0, atol=1e-15)
    np.testing.assert_allclose(v_a, v_prev, rtol=1e-12)
    q_b, v_b, _ = ref.at(dt)
    np.testing.assert_allclose(q_b, q0 + v * dt, atol=1e-15)
    np.testing.assert_allclose(v_b, v, rtol=1e-12)
    np.testing.assert_allclose(ref.at(2 * dt)[0], q0 + v * dt, atol=1e-15)  # clamped to the period

    h = 1e-6 * dt
    for tau in np.linspace(0.05, 0.95, 7) * dt:
        q_m, v_m, _ = ref.at(tau - h)
        q_p, v_p, _ = ref.at(tau + h)
        _, v_t, a_t = ref.at(tau)
        np.testing.assert_allclose((q_p - q_m) / (2 * h), v_t, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose((v_p - v_m) / (2 * h), a_t, rtol=1e-5, atol=1e-5)

    # the next period starts where and how this one ended: position and velocity continuous
    v_next = rng.normal(size=5)
    ref.next_period(v_next, dt)
    q_c, v_c, _ = ref.at(0.0)
    np.testing.assert_allclose(q_c, q_b, atol=1e-15)
    np.testing.assert_allclose(v_c, v_b, rtol=1e-12)

    ref.hold(q_start)
    for tau in (0.0, 0.5 * dt, dt):
        q_h, v_h, a_h = ref.at(tau)
        np.testing.assert_array_equal(q_h, q_start)
        np.testing.assert_array_equal(v_h, 0.0)
        np.testing.assert_array_equal(a_h, 0.0)


def test_hermite_samples_are_the_reference_at_each_time():
    rng = np.random.default_rng(3)
    ref = HermiteReference(rng.normal(size=4))
    ref.next_period(rng.normal(size=4), 0.01)
    ref.next_period(rng.normal(size=4), 0.01)
    taus = np.array([-0.001, 0.0, 0.0025, 0.007, 0.01, 0.02])
    q, v, a = ref.sample(taus)
    assert q.shape == v.shape == a.shape == (len(taus), 4)
    for k, tau in enumerate(taus):
        s = min(max(tau / 0.01, 0.0), 1.0)
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, 3 * s**2 - 2 * s**3, s**3 - s**2
        expected = h00 * ref.q0 + h10 * 0.01 * ref.v0 + h01 * ref.q1 + h11 * 0.01 * ref.v1
        np.testing.assert_allclose(q[k], expected, atol=1e-14)
        for x, y in zip((q[k], v[k], a[k]), ref.at(tau), strict=True):
            np.testing.assert_array_equal(x, y)


# --- the servo ---------------------------------------------------------------------------------------------------


def mass_matrix_and_bias(model, data, state):
    """MuJoCo's `M` and `qfrc_bias` at the state in `data`, in Pinocchio's base-first dof order."""
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    p = np.concatenate([np.arange(6), state.qvel_joints])
    return M[np.ix_(p, p)], data.qfrc_bias[p].copy()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_feedforward_map_gives_the_joints_the_reference_acceleration(g1, mj, seed):
    """`tau_ff = S a_ref + c` from the once-per-period map is the free-base inverse dynamics: applied alone, the
    joints accelerate at `a_ref` whatever the base does."""
    model, data, state = mj
    rng = np.random.default_rng(seed)
    q, v = random_state(g1, rng)
    state.to_mujoco(q, v, data.qpos, data.qvel)
    data.qfrc_applied[:] = 0.0
    M, bias = mass_matrix_and_bias(model, data, state)
    servo = JointServo(np.ones(g1.n), 30.0, 1.0)
    S, c = servo.feedforward_map(M, bias)
    a_ref = 10.0 * rng.normal(size=(3, g1.n))  # rows: samples in time, as the simulation passes them
    tau_ff = servo.controls(np.zeros_like(a_ref), np.zeros_like(a_ref), a_ref, S, c)
    for a, tau in zip(a_ref, tau_ff, strict=True):
        state.joint_vector_to_mujoco(tau, data.qfrc_applied)
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qacc[state.qvel_joints], a, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(S, S.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(S) > 0.0)
    without = JointServo(np.ones(g1.n), 30.0, 1.0, feedforward=False)
    zero = np.zeros(g1.n)
    np.testing.assert_array_equal(without.controls(zero, zero, a_ref[0], *without.feedforward_map(M, bias)), 0.0)
    data.qfrc_applied[:] = 0.0


def test_servo_torque_is_computed_at_each_physics_step_start_and_held(g1):
    """A 1 kHz digital servo: the torque of a physics step is the servo law at the state measured at its start,
    with the reference at the step's midpoint and the feed-forward map extrapolated from the last two periods'."""
    sim = DynamicSimulation(g1)
    rng = np.random.default_rng(5)
    q = sim.q
    for _ in range(5):
        v_cmd = np.zeros(g1.nv)
        v_cmd[6:] = 0.3 * rng.normal(size=g1.n)
        q, _ = sim.step(q, v_cmd, 0.01)
    qj, vj = sim.state.qpos_joints, sim.state.qvel_joints
    maps, h = [], sim.physics_dt
    for k in range(2):  # two periods of one physics step each: each one's torque is left in qfrc_applied
        data = mujoco.MjData(sim.model)
        data.qpos[:], data.qvel[:] = sim.data.qpos, sim.data.qvel
        M, bias = mass_matrix_and_bias(sim.model, data, sim.state)
        maps.append(sim.servo.feedforward_map(M, bias))
        q, _ = sim.step(q, v_cmd, h)
        q_ref, v_ref, a_ref = (x[None] for x in sim.reference.at(0.5 * h))
        (S, c), trend = maps[-1], None
        if k == 1:  # the previous period had the same dt: the map moves on as it did
            trend = (np.array([0.5]), S - maps[0][0], c - maps[0][1])
        else:  # after periods of another dt, the map at the measured state alone: the servo law at that state
            np.testing.assert_allclose(sim.servo.controls(q_ref, v_ref, a_ref, S, c)[0], sim.servo.torque(
                M, bias, np.zeros(g1.n), np.zeros(g1.n), q_ref[0], v_ref[0], a_ref[0]), rtol=1e-12, atol=1e-12)
        u = sim.servo.controls(q_ref, v_ref, a_ref, S, c, trend)[0]
        expected = u - sim.servo.kp * data.qpos[qj] - sim.servo.kd * data.qvel[vj]
        np.testing.assert_allclose(sim.data.qfrc_applied[vj], expected, rtol=1e-10, atol=1e-10)
        np.testing.assert_array_equal(sim.data.qfrc_applied[:6], 0.0)  # internal torques only: the base is free
        assert np.max(np.abs(expected)) > 0.1  # N m: else the comparison would not test it
    assert np.max(np.abs(maps[1][1] - maps[0][1])) > 0.0  # the trend term was not zero


# --- closed loop on physics ----------------------------------------------------------------------------------------


_runs: dict[tuple, dict] = {}


def dynamic_run(g1, name: str, *overrides: str) -> dict:
    """The summary of a closed-loop dynamic run (cached: several tests read the same run)."""
    key = (name, *overrides)
    if key not in _runs:
        scenario = load_scenario(SCENARIOS / f"{name}.toml", ['sim="dynamic"', *overrides])
        _runs[key] = ScenarioRunner(scenario, robot=g1).run().summary
    return _runs[key]


def bound_failures(s: dict) -> list[str]:
    checks = [
        ("final_orientation_error_deg", s["final_orientation_error_deg"] < 0.5),
        ("max_momentum_residual", s["max_momentum_residual"] < 1e-9),
        ("dynamic_linear_momentum_drift", s["dynamic_linear_momentum_drift"] < 1e-6),
        ("dynamic_angular_momentum_drift", s["dynamic_angular_momentum_drift"] < 1e-6),
        ("min_capsule_distance_m", s["min_capsule_distance_m"] >= s["safety_margin_m"] - 1e-3),
        ("qp_failures", s["qp_failures"] == 0),
        ("joint_limit_violations", s["joint_limit_violations"] == 0),
        ("velocity_limit_violations", s["velocity_limit_violations"] == 0),
        ("acceleration_limit_violations", s["acceleration_limit_violations"] == 0),
        ("measured_joint_limit_excess_rad", s["measured_joint_limit_excess_rad"] < 1e-4),
        ("max_velocity_reversals_per_s", s["max_velocity_reversals_per_s"] < 2),
    ]
    return [f"{key} = {s[key]}" for key, ok in checks if not ok]


@pytest.mark.parametrize("name", ORIENTATION)
def test_closed_loop_dynamic_orientation_meets_the_bounds(g1, name):
    s = dynamic_run(g1, name)
    assert s["sim"] == "dynamic" and s["duration_s"] == 20.0
    assert "kinematic_dynamic_gap_deg" in s  # it did run on physics
    assert bound_failures(s) == []


def test_closed_loop_dynamic_momentum_drift_over_30_s(g1):
    s = dynamic_run(g1, "g1_yaw_90", "duration_s=30")
    assert s["duration_s"] == 30.0 and s["steps"] == 3000
    assert s["dynamic_linear_momentum_drift"] < 1e-6  # kg m/s
    assert s["dynamic_angular_momentum_drift"] < 1e-6  # kg m^2/s
    assert s["final_orientation_error_deg"] < 0.5
    assert bound_failures(s) == []


def test_closed_loop_dynamic_visual_servoing_converges(g1):
    s = dynamic_run(g1, VS)
    assert s["sim"] == "dynamic" and s["features"] == "projected" and s["duration_s"] == 15.0
    assert s["final_feature_error"] < 1e-3
    assert s["final_feature_error"] < 1e-2 * s["initial_feature_error"]
    assert s["dynamic_linear_momentum_drift"] < 1e-6
    assert s["dynamic_angular_momentum_drift"] < 1e-6
    assert s["qp_failures"] == 0


# --- open loop: --compare-dynamics --------------------------------------------------------------------------------


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", "run", *args], capture_output=True, text=True)


def test_compare_dynamics_through_the_cli(tmp_path):
    out = tmp_path / "run"
    proc = run_cli(str(SCENARIOS / "g1_yaw_90.toml"), "--out", str(out), "--compare-dynamics",
                   "--set", "duration_s=30", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert "kinematic/dynamic base gap" in proc.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["sim"] == "kinematic" and s["duration_s"] == 30.0
    assert s["final_orientation_error_deg"] < 0.5  # the kinematic run itself
    assert 0.0 < s["kinematic_dynamic_gap_deg"] < 0.5
    assert s["max_kinematic_dynamic_gap_deg"] >= s["kinematic_dynamic_gap_deg"]
    assert s["dynamic_linear_momentum_drift"] < 1e-6
    assert s["dynamic_angular_momentum_drift"] < 1e-6


@pytest.mark.parametrize("name", ["g1_pitch_90", "g1_roll_90"])
def test_compare_dynamics_gap_over_30_s(g1, name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml", ["duration_s=30"])
    assert scenario.sim == "kinematic"
    result = ScenarioRunner(scenario, robot=g1).run()
    assert result.q.shape[0] == 3001
    c = compare_dynamics(g1, result.q, result.v, scenario.dt, scenario.physics_dt)
    assert 0.0 < c["kinematic_dynamic_gap_deg"] < 0.5, c
    assert c["dynamic_linear_momentum_drift"] < 1e-6, c
    assert c["dynamic_angular_momentum_drift"] < 1e-6, c
    assert c["dynamic_joint_tracking_error_rad"] < 1e-2, c


def test_compare_dynamics_refuses_a_dynamic_scenario(tmp_path):
    out = tmp_path / "run"
    proc = run_cli(str(SCENARIOS / "g1_yaw_90.toml"), "--out", str(out), "--compare-dynamics",
                   "--set", 'sim="dynamic"', "--set", "duration_s=0.1", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert "--compare-dynamics" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


# --- scenario keys -------------------------------------------------------------------------------------------------

OCCLUDE_GREEN = 'occlusions=[{marker="green", from_s=1.0, to_s=2.0}]'


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["physics_dt=0.003"], "physics_dt"),  # 0.01 / 0.003 is not an integer
        (["physics_dt=0.004"], "physics_dt"),
        (['sim="rigid"'], "sim"),
        (['features="ray_traced"'], "features"),
        ([OCCLUDE_GREEN], "occlusions"),  # features = "projected" (the default)
        (['features="rendered"', 'occlusions=[{marker="purple", from_s=1.0, to_s=2.0}]'], "occlusions[0].marker"),
    ],
)
def test_bad_dynamic_and_camera_keys_name_their_key(overrides, key):
    with pytest.raises(ConfigError) as info:
        load_scenario(SCENARIOS / f"{VS}.toml", overrides)
    assert info.value.key == key
    assert key in str(info.value)


def test_unknown_marker_colour_in_a_scenario_file(tmp_path):
    text = (SCENARIOS / f"{VS}.toml").read_text()
    # top-level keys must come before the first table: right after the description line
    head, rest = text.split("\n", 1)
    text = f'{head}\nfeatures = "rendered"\n{rest}\n[[occlusions]]\nmarker = "magenta"\nfrom_s = 1.0\nto_s = 2.0\n'
    path = tmp_path / "bad_marker.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.key == "occlusions[0].marker"
    assert "magenta" in str(info.value) and str(path) in str(info.value)
    # the same file with a colour the board has is accepted
    path.write_text(text.replace('"magenta"', '"green"'))
    assert load_scenario(path).occlusions[0].marker == 1


def test_good_dynamic_and_camera_keys_are_read():
    s = load_scenario(SCENARIOS / f"{VS}.toml",
                      ['sim="dynamic"', "physics_dt=0.0025", 'features="rendered"', "camera_hz=30",
                       "board.marker_radius_m=0.02", 'occlusions=[{marker="yellow", from_s=1.0, to_s=2.5}]'])
    assert (s.sim, s.physics_dt, s.features, s.camera_hz) == ("dynamic", 0.0025, "rendered", 30.0)
    assert s.board.marker_radius == 0.02
    assert [(o.marker, o.from_s, o.to_s) for o in s.occlusions] == [(3, 1.0, 2.5)]


def test_a_diverging_simulation_is_an_error_not_a_silent_reset(g1):
    """MuJoCo resets a diverged simulation to its initial state with only a warning; here it is an error."""
    sim = DynamicSimulation(g1)
    stiff = JointServo(np.ones(g1.n), 1.0, 1.0)
    stiff.kp, stiff.kd = sim.servo.kp * 1e4, sim.servo.kd  # far too stiff for a 1 ms step
    sim.set_servo(stiff)
    v = np.zeros(g1.nv)
    v[6] = 0.5
    q = sim.q
    with pytest.raises(RuntimeError, match="diverged"):
        for _ in range(50):
            q, _ = sim.step(q, v, 0.01)


def test_the_core_key_reaches_the_kinematic_prediction(g1):
    from app.sim.factory import make_simulation
    from app.sim.kinematic import CompiledKinematicSimulation

    assert isinstance(make_simulation("dynamic", g1, 1e-3, "compiled").prediction, CompiledKinematicSimulation)
    assert not isinstance(make_simulation("dynamic", g1, 1e-3, "python").prediction, CompiledKinematicSimulation)


def test_bench_dynamics_says_where_a_control_period_goes():
    """`bench --dynamics`' parts of a dynamic run (no speed bound here: the figures are the benchmark's)."""
    from app.bench.dynamics import _physics_step_floor, _real_time_factor
    from app.bench.machine import machine as bench_machine

    run = _real_time_factor(SCENARIOS / "g1_yaw_90.toml", ["duration_s=0.5", 'sim="dynamic"'])
    parts = run["sim_ms_per_period"]
    assert set(parts) == {"prediction", "servo", "physics"}
    assert all(v > 0.0 for v in parts.values())
    assert run["control_and_rest_ms_per_period"] > 0.0  # the timed parts are within the run's wall time
    assert "sim_ms_per_period" not in _real_time_factor(SCENARIOS / "g1_yaw_90.toml", ["duration_s=0.1"])
    floor = _physics_step_floor("g1", steps=200)
    assert floor["physics_dt"] == 1e-3 and 0.0 < floor["mj_step_us_min"] <= floor["mj_step_us_median"]
    machine = bench_machine()
    assert machine["cores"] >= 1 and isinstance(machine["cpu"], str)
