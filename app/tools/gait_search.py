"""`orbit-teleop gaits ROBOT`, offline beside the capsule fit: the loop that turns the base most per cycle about one
body axis, under the hard limits, for each axis and direction; the controller reads the library it writes
(`app.gaits.library`) and never runs this.

Variables: the cosine and sine coefficients of the joints the robot's `[gaits]` table names, at a period `T`
(each of the robot's `periods_s` in turn; the fastest gait in deg/s is kept). Maximised: the rotation per cycle
about the axis, `direction * r_axis`, less a penalty on the rotation about the other two axes. Constraints
(SLSQP, started from a small collision-free loop, so the search stays on the feasible side as a barrier method
would): each joint's amplitude within what its velocity and acceleration limits allow at `T`
(`A_j <= margin min(v_max / w, a_max / w^2)`); every joint within its range (with its margin) all along the loop;
every non-adjacent capsule pair on bodies that move relative to each other (all of them, not only the
controller's listed pairs) at least `d_s + clearance` apart at `samples` phases along the loop, checked
afterwards at 4x as many phases.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from app.config.errors import ConfigError
from app.config.fields import check_float
from app.gaits.library import gait_joints, library_path, markdown_table, table_rows, write_library
from app.gaits.loop import AXES, Gait, Holonomy, shortest_period
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel


@dataclass(frozen=True)
class GaitSearch:
    joints: tuple[str, ...]  # the joints a gait may move
    d_s: float = 0.03
    clearance: float = 0.01  # m kept beyond d_s along the loop, for the closed loop's tracking
    samples: int = 48  # phases at which distances are constrained (24 let fast loops cross between them)
    holonomy_steps: int = 32
    off_axis_weight: float = 4.0
    seeds: int = 3
    max_iterations: int = 80
    initial_amplitude: float = 0.05
    limit_margin: float = 0.95  # of the velocity and acceleration limits
    period: float = 1.26  # s


class LoopEvaluator:
    """Rotation, distances and joint excursions of a loop given its coefficients."""

    def __init__(self, robot, search: GaitSearch):
        self.robot = robot
        self.search = search
        cfg = robot.config
        self.capsules = CapsuleSet(robot.model, cfg.capsules, non_adjacent_pairs(robot))
        self.data = robot.model.createData()
        self.holonomy = Holonomy(robot, search.holonomy_steps)
        self.index = np.array([robot.joint_index(j) for j in search.joints])
        self.center = robot.q_d[7:].copy()
        self.q = robot.q_d.copy()

    def coefficients(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = len(self.index)
        c = np.zeros(self.robot.n)
        s = np.zeros(self.robot.n)
        c[self.index], s[self.index] = x[:m], x[m:]
        return c, s

    def path(self, x: np.ndarray):
        c, s = self.coefficients(x)
        return lambda phi: self.center + c * (np.cos(phi) - 1.0) + s * np.sin(phi)

    def rotation(self, x: np.ndarray) -> np.ndarray:
        return self.holonomy.rotation(self.path(x))

    def distances(self, x: np.ndarray, samples: int) -> np.ndarray:
        """samples x pairs distances along the loop."""
        path = self.path(x)
        out = []
        for posture in (path(phi) for phi in np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)):
            self.q[7:] = posture
            pin.forwardKinematics(self.robot.model, self.data, self.q)
            a, b = self.capsules.world_segments(self.data)
            out.append(self.capsules.distances(a, b).d)
        return np.array(out)

    def period(self, x: np.ndarray) -> float:
        c, s = self.coefficients(x)
        lim = self.robot.limits
        return shortest_period(np.hypot(c, s), lim.v_max, lim.a_max, self.search.limit_margin)

    def amplitude_margin(self, x: np.ndarray) -> np.ndarray:
        """>= 0 when each moved joint's amplitude is within what its limits allow at the search period."""
        c, s = self.coefficients(x)
        lim = self.robot.limits
        w = 2.0 * np.pi / self.search.period
        cap = self.search.limit_margin * np.minimum(lim.v_max / w, lim.a_max / w**2)
        i = self.index
        return (cap[i] ** 2 - c[i] ** 2 - s[i] ** 2) / cap[i]

    def range_margin(self, x: np.ndarray) -> np.ndarray:
        """>= 0 when every moved joint stays within its range: lower <= q_c - c -+ A <= upper."""
        c, s = self.coefficients(x)
        A = np.hypot(c, s)
        lim = self.robot.limits
        mid = self.center - c
        i = self.index
        return np.concatenate([(mid - A - lim.q_lower)[i], (lim.q_upper - mid - A)[i]])


def optimize_gait(robot, axis: int, direction: int, search: GaitSearch, log=None,
                  periods: tuple[float, ...] | None = None) -> Gait:
    """The fastest (deg/s) of the local optima over `periods` (default: the search's own) and seeds."""
    log = log or (lambda msg: None)
    best = None
    for period in periods or (search.period,):
        log(f"  period {period:g} s")
        try:
            gait = _optimize_at_period(robot, axis, direction, dataclasses.replace(search, period=period), log)
        except RuntimeError as e:
            log(f"    {e}")
            continue
        rate = direction * gait.rotation[axis] / gait.period
        if best is None or rate > best[0]:
            best = (rate, gait)
    if best is None:
        raise RuntimeError(f"no feasible loop found for {AXES[axis]} {direction:+d}")
    return best[1]


def _optimize_at_period(robot, axis: int, direction: int, search: GaitSearch, log) -> Gait:
    ev = LoopEvaluator(robot, search)
    m = len(ev.index)
    rng = np.random.default_rng(1000 * axis + (direction > 0))
    others = [k for k in range(3) if k != axis]

    def objective(x):
        r = ev.rotation(x)
        return -(direction * r[axis] - search.off_axis_weight * float(np.sum(r[others] ** 2)))

    def collision(x):
        return ev.distances(x, search.samples).ravel() - (search.d_s + search.clearance)

    def margins(x):
        return np.concatenate([ev.range_margin(x), ev.amplitude_margin(x)])

    constraints = [{"type": "ineq", "fun": collision}, {"type": "ineq", "fun": margins}]
    best = None
    for seed in range(search.seeds):
        t0 = time.perf_counter()
        x0 = rng.normal(scale=search.initial_amplitude, size=2 * m)
        for _ in range(20):  # a collision-free, in-range start
            if np.min(collision(x0)) > 0 and np.min(margins(x0)) > 0:
                break
            x0 *= 0.5
        res = minimize(objective, x0, method="SLSQP", constraints=constraints,
                       options={"maxiter": search.max_iterations, "ftol": 1e-7})
        x = res.x

        def fine_ok(x):  # d_s at 4x the phases (big loops can cross between the search's samples)
            return np.min(ev.distances(x, 4 * search.samples)) >= search.d_s + 0.25 * search.clearance

        for _ in range(60):  # an iterate a little outside (iteration limit): shrink the loop toward its centre
            if np.min(collision(x)) >= 0.0 and np.min(margins(x)) >= 0.0 and fine_ok(x):
                break
            x = 0.99 * x
        feasible = np.min(collision(x)) >= 0.0 and np.min(margins(x)) >= 0.0 and fine_ok(x)
        rate = -objective(x) / search.period
        log(f"    {AXES[axis]}{'+' if direction > 0 else '-'} seed {seed}: {np.degrees(rate):.1f} deg/s "
            f"({'feasible' if feasible else 'infeasible'}, {res.nit} iterations, {time.perf_counter() - t0:.0f} s)")
        if feasible and (best is None or rate > best[0]):
            best = (rate, x)
    if best is None:
        raise RuntimeError(f"no feasible loop found for {AXES[axis]} {direction:+d}")
    return make_gait(ev, axis, direction, best[1])


def make_gait(ev: LoopEvaluator, axis: int, direction: int, x: np.ndarray) -> Gait:
    """The loop as stored: its rotation integrated finely (the search's 32 segments are 0.6 % off)."""
    c, s = ev.coefficients(x)
    center = ev.center
    fine = Holonomy(ev.robot, 512)
    rotation = fine.rotation(ev.path(x))
    scales = []
    for scale in (0.25, 0.5, 0.75, 1.0):
        r = fine.rotation(lambda phi, k=scale: center + k * (c * (np.cos(phi) - 1.0) + s * np.sin(phi)))
        scales.append((scale, float(r[axis])))
    return Gait(
        name=f"{AXES[axis]}{'+' if direction > 0 else '-'}", axis=axis, direction=direction, period=ev.period(x),
        center=center.copy(), c=c, s=s, rotation=rotation,
        min_distance=float(ev.distances(x, 720).min()), scale_rotation=tuple(scales),
    )


def search_library(robot_name: str, seeds: int, iterations: int, d_s: float, write: bool = True,
                   log: Callable[[str], None] | None = None) -> tuple[str, Path | None]:
    """`orbit-teleop gaits ROBOT`: one gait per body axis and direction, checked options first; returns the
    library's table and the file written (None when not `write`). No feasible loop for one of them is a
    ConfigError that says what to change."""
    robot = RobotModel.load(robot_name)
    joints = gait_joints(robot, robot_name)
    search = GaitSearch(joints=joints, seeds=int(check_float("--seeds", seeds, minimum=1, maximum=100)),
                        max_iterations=int(check_float("--iterations", iterations, minimum=1, maximum=10_000)),
                        d_s=check_float("--d-s", d_s, minimum=0.0, maximum=0.5))
    gaits = []
    for axis in range(3):
        for direction in (1, -1):
            try:
                gaits.append(optimize_gait(robot, axis, direction, search, periods=robot.config.gait_periods,
                                           log=log))
            except RuntimeError as e:
                raise ConfigError("gaits", f"{e}: try more --seeds or --iterations, a smaller --d-s, or other "
                                           f"[gaits] joints") from None
    table = markdown_table(table_rows(gaits, robot))
    if not write:
        return table, None
    path = library_path(robot)
    write_library(path, robot, gaits, f"orbit-teleop gaits {robot_name} --seeds {seeds} --iterations {iterations} "
                                      f"--d-s {d_s}")
    return table, path
