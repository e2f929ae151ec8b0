"""The least image-feature error any configuration of the robot reaches for a visual-servoing scenario: a bound
that no planner, no path and no controller beats.

Momentum conservation fixes the centre of mass where it starts; every base attitude is reachable (by loops) and
every joint configuration within the ranges. Over those, the camera's pose that the features ask for may still be
out of reach: the camera sits at a lever arm from the centre of mass, and turning the body about an axis that
misses the camera moves it. Collisions are ignored, so the true bound is at least this.

    python -m app.bench.mpc reach scenarios/g1_vs_optical_axis_90.toml [--starts 6]

`min_{R_b, q_j} || s(q) - s_d ||` subject to `com(q) = com(q_0)` (it sets the base position) and
`q_lower <= q_j <= q_upper`: bounded least squares (scipy), from `starts` starting points (the shortest turn about
the optical axis either way, then random ones around `q_d`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def best_feature_error(scenario_path: str, starts: int = 6, seed: int = 0) -> dict:
    from scipy.optimize import least_squares

    from app.config.scenario import load_scenario
    from app.rig import Rig, resolve_target

    scenario = load_scenario(scenario_path)
    if scenario.mode != "visual_servoing":
        raise ValueError(f"{scenario_path}: mode is {scenario.mode!r}, not visual_servoing")
    rig = Rig(scenario)
    robot = rig.robot
    model, data = robot.model, robot.model.createData()
    q0 = rig.q.copy()
    s_d = resolve_target(scenario, rig.world, scenario.target, "target")
    com0 = rig.world.com0
    R0 = pin.Quaternion(q0[3:7]).normalized().matrix()
    lo, hi = robot.limits.q_lower, robot.limits.q_upper

    def residual(z: np.ndarray) -> np.ndarray:
        q = q0.copy()
        q[7:] = z[3:]
        q[3:7] = pin.Quaternion(pin.exp3(z[:3]) @ R0).coeffs()
        q[:3] = 0.0
        q[:3] = com0 - pin.centerOfMass(model, data, q)
        return (rig.world.features(q).s - s_d).ravel()

    axis = rig.world.oMc0.rotation[:, 2]  # the optical axis, world
    angle = _turn_in_image(rig.features.s, s_d)
    rng = np.random.default_rng(seed)
    errors = []
    for k in range(starts):
        if k < 2:
            z0 = np.concatenate([(1 if k == 0 else -1) * angle * axis, q0[7:]])
        else:
            z0 = np.concatenate([angle * axis + 0.3 * rng.standard_normal(3),
                                 np.clip(robot.q_d[7:] + 0.3 * rng.standard_normal(robot.n), lo, hi)])
        r = least_squares(residual, z0, bounds=(np.r_[-10.0 * np.ones(3), lo], np.r_[10.0 * np.ones(3), hi]),
                          max_nfev=3000)
        errors.append(float(np.linalg.norm(r.fun)))
    return {"scenario": str(scenario_path), "start_error": float(np.linalg.norm(rig.features.s - s_d)),
            "best_error": min(errors), "errors": errors, "starts": starts,
            "camera_axis_to_com_m": _axis_to_com(rig.world.oMc0, com0)}


def _turn_in_image(s: np.ndarray, s_d: np.ndarray) -> float:
    """The angle that turns the features `s` onto `s_d` about their centre in the image: the turn about the
    optical axis the target asks for, the first guess."""
    s = s - s.mean(axis=0)
    d = s_d - s_d.mean(axis=0)
    return float(np.arctan2(np.sum(s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0]), np.sum(s * d)))


def _axis_to_com(oMc: pin.SE3, com: np.ndarray) -> float:
    z = oMc.rotation[:, 2]
    off = oMc.translation - com
    return float(np.linalg.norm(off - off.dot(z) * z))
