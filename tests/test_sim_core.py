"""The compiled simulation step (app.sim._sim_core) and run bookkeeping (app.runner._metrics_core) equal their Python
references."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.config.scenario import load_scenario
from app.model.attitude import orientation_error
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.runner.metrics import CompiledRunBookkeeping, RunBookkeeping
from app.runner.run import ScenarioRunner
from app.sim.kinematic import CompiledKinematicSimulation, KinematicSimulation, sim_core
from tests.conftest import SCENARIOS


def random_state(robot, rng, joint_scale=0.4):
    """A configuration anywhere in space, the joints spread around q_d (some capsule pairs then penetrate)."""
    q = robot.q_d.copy()
    q[:3] = rng.normal(size=3)
    q[3:7] = pin.Quaternion(pin.exp3(rng.normal(size=3))).coeffs()
    q[7:] += rng.normal(scale=joint_scale, size=robot.nv - 6)
    return q


@pytest.fixture(scope="module")
def sims(g1):
    return KinematicSimulation(g1), CompiledKinematicSimulation(g1)


@pytest.fixture(scope="module")
def all_pairs(g1):
    return CapsuleSet(g1.model, g1.config.capsules, non_adjacent_pairs(g1))


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_base_solve_equals_the_python_fixed_point(g1, sims, dt):
    python, compiled = sims
    rng = np.random.default_rng(1)
    for _ in range(30):
        q = random_state(g1, rng)
        v = rng.normal(scale=1.5, size=g1.nv)
        q_py, v_py = python.step(q, v.copy(), dt)
        q_c, v_c = compiled.step(q, v, dt)
        assert np.max(np.abs(q_c - q_py)) <= 1e-12
        assert np.max(np.abs(v_c - v_py)) * dt <= 1e-12
        np.testing.assert_allclose(v_c[6:], v[6:], rtol=1e-14)  # the joints move as commanded
        assert np.linalg.norm(compiled.integrated_momentum(q, q_c, dt)) < 1e-9  # and the base conserves momentum
        assert compiled.iterations >= 2


def test_integrated_momentum_and_com_equal_python(g1, sims):
    """On arbitrary pairs of configurations (not conserving steps): the momentum is O(1) there."""
    python, compiled = sims
    rng = np.random.default_rng(2)
    for _ in range(30):
        q, q_next = random_state(g1, rng), random_state(g1, rng)
        h_py, h_c = python.integrated_momentum(q, q_next, 0.01), compiled.integrated_momentum(q, q_next, 0.01)
        assert np.linalg.norm(h_py) > 1.0
        assert np.max(np.abs(h_c - h_py)) <= 1e-10 * np.max(np.abs(h_py))
        assert np.max(np.abs(compiled.com(q) - python.com(q))) <= 1e-12


def test_min_distance_over_all_pairs_equals_the_segment_distances(g1, all_pairs):
    """coal's capsule distances in C++ against the exact numpy segment distances, penetrating pairs included."""
    python, compiled = RunBookkeeping(g1, all_pairs), CompiledRunBookkeeping(g1, all_pairs)
    rng = np.random.default_rng(3)
    signs = set()
    for _ in range(100):
        q = random_state(g1, rng, joint_scale=0.8)
        d_py, d_c = python.min_distance(q), compiled.min_distance(q)
        assert abs(d_c - d_py) <= 1e-9
        signs.add(d_py > 0)
    assert signs == {True, False}  # both separated and penetrating minima were compared
    assert compiled.min_distance(g1.q_d) == pytest.approx(python.min_distance(g1.q_d), abs=1e-9)


def test_bookkeeping_over_a_trajectory_equals_python(g1, all_pairs, sims):
    _, sim = sims
    python, compiled = RunBookkeeping(g1, all_pairs), CompiledRunBookkeeping(g1, all_pairs)
    rng = np.random.default_rng(4)
    q = g1.q_d.copy()
    python.reset(q)
    compiled.reset(q)
    R_target = pin.exp3(np.array([0.3, -0.2, 1.0]))
    for _ in range(200):
        v = np.zeros(g1.nv)
        v[6:] = rng.normal(scale=0.5, size=g1.nv - 6)
        q_next, _ = sim.step(q, v, 0.01)
        python.step(q, q_next)
        compiled.step(q, q_next)
        q = q_next
        assert sim_core().orientation_error(q, R_target) == pytest.approx(orientation_error(q, R_target), abs=1e-12)
    assert np.linalg.norm(python.turn) > 0.05
    assert np.max(np.abs(compiled.turn - python.turn)) <= 1e-12
    assert compiled.com_drift == pytest.approx(python.com_drift, abs=1e-12)
    assert compiled.min_all_pairs == pytest.approx(python.min_all_pairs, abs=1e-9)


def test_a_run_with_the_compiled_steps_equals_the_python_run(g1):
    """g1_yaw_90 for 3 s through the runner, once with the compiled simulation and bookkeeping, once with the
    Python references (the same controller): the figures of the summary agree."""
    scenario = load_scenario(SCENARIOS / "g1_yaw_90.toml", ["duration_s=3.0"])
    compiled = ScenarioRunner(scenario, robot=g1)
    python = ScenarioRunner(scenario, robot=g1)
    python.rig.sim, python.book = KinematicSimulation(g1), RunBookkeeping(g1, python.all_pairs)
    a, b = compiled.run(), python.run()
    sa, sb = a.summary, b.summary
    for key, value in sa.items():
        if isinstance(value, int) and not isinstance(value, bool):
            assert sb[key] == value, key
    assert sa["final_orientation_error_deg"] == pytest.approx(sb["final_orientation_error_deg"], abs=1e-4)
    assert sa["min_capsule_distance_all_pairs_m"] == pytest.approx(sb["min_capsule_distance_all_pairs_m"], abs=1e-6)
    assert sa["max_com_drift_m"] == pytest.approx(sb["max_com_drift_m"], abs=1e-9)
    np.testing.assert_allclose(sa["net_turn_deg"], sb["net_turn_deg"], atol=1e-6)
    assert sa["net_turn_deg"][2] > 10.0
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)


def test_bad_arrays_are_refused_with_the_argument_named(g1, sims):
    _, compiled = sims
    with pytest.raises(ValueError, match="q"):
        compiled.step(np.zeros(g1.nq - 1), np.zeros(g1.nv), 0.01)
    with pytest.raises(ValueError, match="h"):
        compiled._core.integrated_momentum(g1.q_d, g1.q_d, 0.01, np.zeros(5))


def test_a_fixed_point_that_does_not_converge_raises(g1):
    sim = CompiledKinematicSimulation(g1, max_iterations=1)
    v = np.zeros(g1.nv)
    v[6:] = 2.0
    with pytest.raises(RuntimeError, match="did not converge"):
        sim.step(g1.q_d, v, 0.01)


def test_the_headless_breakdown_accounts_for_the_whole_step():
    from app.bench.headless import headless_breakdown

    b = headless_breakdown(seconds=0.5)
    assert b["core"] == "compiled" and b["steps"] == 50
    parts = b["parts_ms"]
    assert set(parts) == {"controller", "sim_step", "integrated_momentum", "bookkeeping", "errors", "rest_of_loop"}
    assert all(v > 0.0 for v in parts.values())
    assert b["real_time_factor"] > 1.0  # 0.5 s simulated in less
