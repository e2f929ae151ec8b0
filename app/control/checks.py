"""A command's checks, the same for both cores (`HierarchicalController`, `CompiledController`): each refuses a bad
value with a `Refusal` naming it, before anything is applied, so that the last valid target is kept."""

from __future__ import annotations

import numpy as np

from app.config.errors import Refusal
from app.config.fields import check_float

_EYE3 = np.eye(3)


def checked_q(q: np.ndarray, nq: int) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (nq,) or not np.isfinite(q).all():
        raise Refusal("q", f"configuration must be {nq} finite numbers")
    return q


def checked_rotation(R_des: np.ndarray) -> np.ndarray:
    """A finite 3x3 rotation matrix (as given, not copied)."""
    R = np.asarray(R_des, dtype=float)
    # A session sets its target every step: this check costs 18 us, np.allclose alone took 40.
    if R.shape != (3, 3) or not np.isfinite(R).all() or np.abs(R.T @ R - _EYE3).max() > 1e-6 \
            or np.linalg.det(R) <= 0.0:
        raise Refusal("target", "the orientation target must be a finite 3x3 rotation matrix")
    return R


def checked_feature_target(s_d: np.ndarray, s_dot_d: np.ndarray | None,
                           s_d_now: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Desired image points (as many as the target in force `s_d_now`, if any) and their velocities."""
    s_d = np.asarray(s_d, dtype=float)
    n = len(s_d_now) if s_d_now is not None else len(s_d)
    if s_d.shape != (n, 2) or not np.all(np.isfinite(s_d)):
        raise Refusal("target", f"desired features must be {n} finite image points (x, y)")
    if s_dot_d is not None:
        s_dot_d = np.asarray(s_dot_d, dtype=float)
        if s_dot_d.shape != s_d.shape or not np.all(np.isfinite(s_dot_d)):
            raise Refusal("target", f"desired feature velocities must be {n} finite (x, y) pairs")
    return s_d, s_dot_d


def checked_gains(lambda_: float | None, k_posture: float | None, k_orientation: float | None, d_s: float | None,
                  d_activation: float) -> tuple[float | None, float | None, float | None, float | None]:
    """Live gain changes (None: unchanged), all checked before any is applied."""
    if lambda_ is not None:
        lambda_ = check_float("lambda", lambda_, positive=True, maximum=100.0, error=Refusal)
    if k_posture is not None:
        k_posture = check_float("k_posture", k_posture, minimum=0.0, maximum=100.0, error=Refusal)
    if k_orientation is not None:
        k_orientation = check_float("k_orientation", k_orientation, positive=True, maximum=100.0, error=Refusal)
    if d_s is not None:
        d_s = check_float("d_s", d_s, minimum=0.0, maximum=d_activation - 1e-3, error=Refusal)
    return lambda_, k_posture, k_orientation, d_s
