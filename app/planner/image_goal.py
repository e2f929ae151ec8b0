"""An image target as the base attitude it asks for: what the planner plans toward in visual servoing.

With zero momentum the centre of mass stays where it is, and the base can be turned to any attitude (by loops)
while the joints end where the plan leaves them (the planned ones at `q_d`, the others as they are). So the camera
can only be where the whole robot, rigidly turned by `R` about its centre of mass, puts it:

    p_c(R) = c + R r,  R_c(R) = R bRc      (r: the camera from the CoM, bRc: its rotation, base frame)

and the attitude an image target `s_d` asks for is

    R* = argmin_R  sum_k || pi(R_c^T (P_k - p_c)) - s_d,k ||^2,   pi(X) = (X/Z, Y/Z)

over the points `P_k` the camera sees (world): the camera's measurement put back in the world at its measured
depths (`points_from_measurement`: exact for projected features, what a real camera gives for rendered ones).
A point nearer than `MIN_DEPTH` (or behind the camera) is projected at that depth and pays a barrier residual
`10 (MIN_DEPTH - Z)`. With the right perturbation `R exp3(delta)` the camera moves by `v_c = -bRc^T [r]x delta`,
`w_c = bRc^T delta`, so a point moves by `dX = bRc^T [r]x delta + [X]x bRc^T delta` and its feature by
`dpi/dX dX`.

Levenberg-Marquardt on SO(3) (`fit`) from the 24 rotations of the cube about the current attitude (the cost has a
basin per way round), `ROUGH` iterations each, then the best `KEPT` to the bottom: a few hundred microseconds in
the compiled planner (`image_goal.cpp`, held equal to this reference by the tests), so the loop's step can do it.
The plan turns the base to `R*`, then the image task finishes from there.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

MIN_DEPTH = 0.05  # m
BARRIER = 10.0
ROUGH, FINE, KEPT = 8, 100, 3  # iterations from every start; then for the best KEPT starts
SAME_COST = 1e-9  # costs this close: the smaller turn is taken


@dataclass(frozen=True)
class ImageGoal:
    """The attitude an image target asks for: `R` (world), its residual (the least feature error a rigid turn
    leaves, normalized: the image task's joints may do better) and the turn from where it was solved (rad)."""

    R: np.ndarray
    residual: float
    turn: float


def points_from_measurement(oMc: pin.SE3, s: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """The measured points (N x 3, world) at their measured depths, seen from the camera pose `oMc`."""
    local = np.column_stack([s * Z[:, None], Z])
    return local @ oMc.rotation.T + oMc.translation


def _cube_rotations() -> list[np.ndarray]:
    """The 24 rotations that map the axes onto the axes (signed permutation matrices of determinant 1), in a fixed
    order (the compiled fit takes them in the same)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[range(3), perm] = signs
            if np.linalg.det(M) > 0:
                out.append(M)
    return out


CUBE = _cube_rotations()


def _hat(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def residual(R, com, r, bRc, points, s_d) -> tuple[np.ndarray, np.ndarray]:
    """The residuals (2N features, then N depth barriers) at `R` and their Jacobian (3N x 3) in `delta`."""
    Rc = R @ bRc
    X = (points - (com + R @ r)) @ Rc
    N = len(points)
    res, J = np.zeros(3 * N), np.zeros((3 * N, 3))
    A = bRc.T @ _hat(r)
    for k in range(N):
        Z = X[k, 2]
        Zf = max(Z, MIN_DEPTH)
        dX = A + _hat(X[k]) @ bRc.T
        res[2 * k:2 * k + 2] = X[k, :2] / Zf - s_d[k]
        if Z > MIN_DEPTH:
            J[2 * k] = (dX[0] - X[k, 0] / Z * dX[2]) / Z
            J[2 * k + 1] = (dX[1] - X[k, 1] / Z * dX[2]) / Z
        else:
            J[2 * k:2 * k + 2] = dX[:2] / MIN_DEPTH
            res[2 * N + k] = BARRIER * (MIN_DEPTH - Z)
            J[2 * N + k] = -BARRIER * dX[2]
    return res, J


def fit(R, com, r, bRc, points, s_d, iterations: int) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt from `R`: the attitude reached and its cost `1/2 |res|^2`."""
    res, J = residual(R, com, r, bRc, points, s_d)
    cost = 0.5 * float(res @ res)
    mu = 1e-3
    for _ in range(iterations):
        delta = -np.linalg.solve(J.T @ J + mu * np.eye(3), J.T @ res)
        if float(np.linalg.norm(delta)) < 1e-12:
            break
        R_new = R @ pin.exp3(delta)
        res_new, J_new = residual(R_new, com, r, bRc, points, s_d)
        cost_new = 0.5 * float(res_new @ res_new)
        if cost_new < cost:
            R, res, J, cost = R_new, res_new, J_new, cost_new
            mu = max(mu / 3.0, 1e-12)
        else:
            mu *= 4.0
            if mu > 1e8:
                break
    return R, cost


def solve(R_now, com, r, bRc, points, s_d) -> ImageGoal:
    """`R*` from the 24 starts (see the module)."""
    def turn(R):
        return float(np.linalg.norm(pin.log3(R_now.T @ R)))

    rough = []
    for C in CUBE:
        R, cost = fit(R_now @ C, com, r, bRc, points, s_d, ROUGH)
        rough.append((cost, turn(R), R))
    rough.sort(key=lambda c: c[:2])
    best = None
    for _, _, R0 in rough[:KEPT]:
        R, cost = fit(R0, com, r, bRc, points, s_d, FINE)
        t = turn(R)
        if best is None or cost < best[0] - SAME_COST or (abs(cost - best[0]) <= SAME_COST and t < best[1]):
            best = (cost, t, R)
    return ImageGoal(best[2], float(np.sqrt(2.0 * best[0])), best[1])


class ImageGoalSolver:
    """The camera's lever from the centre of mass at the posture a plan ends in, and the fit above (`compiled`:
    the compiled planner's, else this module's)."""

    def __init__(self, robot, planned: np.ndarray, compiled: bool = True):
        self.robot = robot
        self.model, self.data = robot.model, robot.model.createData()
        self.planned = np.asarray(planned, dtype=int)
        self._solve = solve
        if compiled:
            from app.planner.compiled import load_planner_core

            core = load_planner_core()
            self._solve = lambda *a: ImageGoal(*core.image_goal(*(np.ascontiguousarray(x, dtype=float) for x in a)))

    def points(self, q: np.ndarray, features) -> np.ndarray:
        """What the camera measures at `q` (`FeatureMeasurement`), put back in the world."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return points_from_measurement(self.data.oMf[self.robot.camera_frame_id], features.s, features.Z)

    def lever(self, q_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`r` and `bRc` (base frame) with the joints at `q_joints` but the planned ones at `q_d`."""
        q = pin.neutral(self.model)
        q[7:] = q_joints
        q[7 + self.planned] = self.robot.q_d[7 + self.planned]
        pin.framesForwardKinematics(self.model, self.data, q)
        bMc = self.data.oMf[self.robot.camera_frame_id]
        com = pin.centerOfMass(self.model, self.data, q, False)
        return bMc.translation - com, bMc.rotation.copy()

    def solve(self, q: np.ndarray, points: np.ndarray, s_d: np.ndarray) -> ImageGoal:
        """`R*` for the target `s_d` (N x 2) of the world points `points` (N x 3), from the measured `q`."""
        r, bRc = self.lever(q[7:])
        com = pin.centerOfMass(self.model, self.data, q, False)
        R_now = pin.Quaternion(q[3:7]).normalized().matrix()
        return self._solve(R_now, com, r, bRc, points, np.asarray(s_d, dtype=float))
