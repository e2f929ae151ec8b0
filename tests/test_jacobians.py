"""Analytic Jacobians against finite differences: camera, image features, collision rows, momentum."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.control.kinematics import KinematicState
from app.control.tasks.visual_servoing import interaction_matrix
from app.model.camera import project_points
from app.sim.world import board_corners

H = 1e-6


def random_q(robot, rng):
    q = pin.randomConfiguration(robot.model, np.r_[-np.ones(7), robot.limits.q_lower],
                                np.r_[np.ones(7), robot.limits.q_upper])
    return q


def test_interaction_matrix_matches_finite_differences():
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.5, -0.4, 0.8], [0.5, 0.4, 2.0], size=(4, 3))  # points in the camera frame
    s = P[:, :2] / P[:, 2:]
    L = interaction_matrix(s, P[:, 2])
    for k in range(6):
        twist = np.zeros(6)
        twist[k] = H
        M = pin.exp6(pin.Motion(twist))  # camera moves by the twist, expressed in its own frame
        P_new = (P - M.translation) @ M.rotation  # static points seen from the moved camera
        s_new = P_new[:, :2] / P_new[:, 2:]
        np.testing.assert_allclose((s_new - s).ravel() / H, L[:, k], atol=1e-5)


def test_camera_jacobian_is_local_and_matches_finite_differences(g1):
    rng = np.random.default_rng(1)
    state = KinematicState(g1)
    q = random_q(g1, rng)
    state.update(q)
    oMc = state.oMc.copy()
    for k in rng.choice(g1.nv, 10, replace=False):
        dv = np.zeros(g1.nv)
        dv[k] = H
        state.update(pin.integrate(g1.model, q, dv))
        fd = pin.log6(oMc.actInv(state.oMc)).vector / H
        state.update(q)
        np.testing.assert_allclose(fd, state.J_cam[:, k], atol=1e-5)


def test_feature_jacobian_L_J_cam_matches_finite_differences(g1):
    rng = np.random.default_rng(2)
    state = KinematicState(g1)
    state.update(g1.q_d)
    board = board_corners(state.oMc, 1.0, 0.3)
    q = g1.q_d.copy()
    q[7:] += rng.uniform(-0.1, 0.1, g1.n)
    state.update(q)
    f = project_points(state.oMc, board, g1.camera)
    J_s = interaction_matrix(f.s, f.Z) @ state.J_cam
    for k in range(g1.nv):
        dv = np.zeros(g1.nv)
        dv[k] = H
        state.update(pin.integrate(g1.model, q, dv))
        f2 = project_points(state.oMc, board, g1.camera)
        np.testing.assert_allclose((f2.s - f.s).ravel() / H, J_s[:, k], atol=1e-5)
        state.update(q)


def test_collision_rows_match_finite_differences_of_distance(g1, g1_capsules):
    """Row `n^T (J_p1 - J_p2)` of eq. 5 is `-d_dot`: check it against d(q + h e_k) for every column."""
    from app.control.constraints.self_collision import SelfCollisionConstraint

    caps = g1_capsules
    assert len(caps.pairs) > 0
    rng = np.random.default_rng(3)
    state = KinematicState(g1)
    constraint = SelfCollisionConstraint(caps, d_s=0.03, d_activation=10.0, xi=0.5, a_max=g1.limits.a_max, dt=0.01)
    checked = 0
    for _ in range(5):
        q = random_q(g1, rng)
        state.update(q)
        rows = constraint.rows(state)
        a, b = caps.world_segments(state.data)
        d0 = caps.distances(a, b).d
        for k in range(g1.nv):
            dv = np.zeros(g1.nv)
            dv[k] = H
            state.update(pin.integrate(g1.model, q, dv))
            a, b = caps.world_segments(state.data)
            d1 = caps.distances(a, b).d
            ok = d0 > 1e-3  # the distance is smooth away from contact
            np.testing.assert_allclose(rows.G[ok, k], -(d1[ok] - d0[ok]) / H, atol=2e-4)
            checked += int(ok.sum())
        state.update(q)
    assert checked > 100


def test_centroidal_map_gives_momentum_of_each_body(g1):
    """`Ag v` against the sum over bodies of their spatial momenta, about the CoM, world-aligned."""
    rng = np.random.default_rng(4)
    m, d = g1.model, g1.model.createData()
    q = random_q(g1, rng)
    v = rng.normal(size=g1.nv)
    Ag = pin.computeCentroidalMap(m, d, q).copy()
    pin.forwardKinematics(m, d, q, v)
    com = pin.centerOfMass(m, d, q)
    h = np.zeros(6)
    for j in range(1, m.njoints):
        oMi = d.oMi[j]
        momentum = oMi.act(m.inertias[j] * d.v[j])  # world frame, about the world origin
        h += pin.SE3(np.eye(3), com).actInv(momentum).vector
    np.testing.assert_allclose(Ag @ v, h, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_numpy_distances_agree_with_coal(g1, g1_capsules, seed):
    rng = np.random.default_rng(10 + seed)
    state = KinematicState(g1)
    state.update(random_q(g1, rng))
    a, b = g1_capsules.world_segments(state.data)
    dist = g1_capsules.distances(a, b)
    coal_d = g1_capsules.compute_distances(state.data)
    p_i, p_j, normal = g1_capsules.witness(np.arange(len(g1_capsules.pairs)))
    for r in range(len(g1_capsules.pairs)):
        d, p1, p2, n = coal_d[r], p_i[r], p_j[r], normal[r]
        if d > 1e-4:
            assert abs(d - dist.d[r]) < 1e-6
            np.testing.assert_allclose(p2 - p1, d * dist.n[r], atol=1e-5)
            np.testing.assert_allclose(n, dist.n[r], atol=1e-5)
