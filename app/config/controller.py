"""Controller settings: the gains and safety distances a scenario or the UI sets, in SI units."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from app.config.errors import ConfigError, InputError
from app.config.fields import check_float

MODES = ("base_orientation", "visual_servoing", "reorient")
CONTROLLERS = ("hierarchy", "placo")
CORES = ("compiled", "python")  # the hierarchy's step: app.control._core (C++), or the Python reference
# Orientation modes: "mpc" plans the limbs over a horizon (app/planner), "strokes" runs the gait library's cycles
# (app/control/reorient.py), "none" the one-shot task alone. In visual servoing "strokes" is the only one (today's).
PLANNERS = ("mpc", "strokes", "none")
DEFAULT_PLANNER = "strokes"
PLANNER_MODELS = ("compiled", "python")  # the planner's model: app.planner._planner_core (C++), or model.py


@dataclass(frozen=True)
class ControllerSettings:
    """Gains in SI (1/s), distances in m. `xi` is the damper gain of eq. 5 (dimensionless, per step)."""

    dt: float = 0.01
    lambda_: float = 1.0  # visual servoing gain
    k_posture: float = 1.0
    k_orientation: float = 2.5  # 1/s: the one-shot finish of a large turn within the gaits' 8 s (docs/reorientation.md)
    eps: float = 1e-3  # level-2 regularization on ||v||^2
    mu: float = 0.05  # level-1 weight on ||v_j - v_prev,j||^2 (against step-to-step reversals)
    mu_posture: float = 5.0  # level-2 weight on ||v_j - v_prev,j||^2 (the posture level's, likewise)
    eps_primary: float = 1e-4  # level-1 damping: damped least squares, no chattering near singularities
    d_s: float = 0.03  # safety distance between capsules
    d_activation: float = 0.15  # pairs closer than this get a damper row
    xi: float = 0.5
    brake_fraction: float = 0.25  # share of a pair's joint-acceleration capability its damper may claim
    solver: str = "daqp"
    core: str = "compiled"  # CORES; applies to the "hierarchy" controller


def is_orientation(mode: str) -> bool:
    """The modes whose target is a base orientation."""
    return mode in ("base_orientation", "reorient")


def check_mode(mode: str, error: type[InputError] = ConfigError) -> str:
    """A mode's name: a scenario's (`ConfigError`), or one asked for at run time (`error=Refusal`)."""
    if mode not in MODES:
        raise error("mode", f"unknown mode {mode!r} (known: {', '.join(MODES)})")
    return mode


@dataclass(frozen=True)
class PlannerSettings:
    """The MPC planner's settings (a scenario's `[mpc]` table), SI units. Weights are per second of plan (running
    costs are integrated over each knot); docs/reorientation.md says what each does."""

    knot_dt: float = 0.1  # s, one knot of the plan
    horizon_s: float = 4.0  # s, long enough to finish a 180 deg turn
    replan_steps: int = 10  # control steps between replans (headless)
    max_iterations: int = 50  # per solve from a cold start
    warm_iterations: int = 6  # per replan, warm-started from the shifted previous plan
    switch_iterations: int = 50  # for a new goal (a waypoint passed, a changed target), warm-started as a replan
    w_attitude: float = 60.0  # running attitude error (log3), pulls the turn early: a time-optimal surrogate
    w_attitude_terminal: float = 200.0
    w_accel: float = 1e-3  # joint accelerations (the control)
    w_velocity: float = 1e-2  # joint velocities
    w_velocity_terminal: float = 10.0  # at rest at the horizon's end
    w_posture: float = 1e-2  # planned joints towards q_d
    w_posture_goal: float = 2.0  # for a goal that asks for the posture too (an image target's attitude, which
    # puts the camera where the image asks only with the joints at q_d): back to q_d early, as the attitude
    w_posture_terminal: float = 200.0  # and at q_d at the horizon's end
    w_limits: float = 1e4  # joint position beyond its range (with the robot's margin)
    w_speed: float = 1e4  # joint speed beyond `speed_fraction` v_max
    w_collision: float = 1e5  # a capsule pair closer than d_s + clearance
    clearance: float = 0.02  # m, kept beyond d_s in the plan, for the tracking QP's dampers
    speed_fraction: float = 0.95  # of v_max, planned
    accel_fraction: float = 0.95  # of a_max: the solver's box bound on the control
    finish_angle: float = 0.05  # rad: within this of the goal the one-shot task finishes (0: the plan holds)
    resync_lag: float = 0.05  # rad: a replan starts from the reference while the joints lag it by less
    brake_s: float = 0.2  # s: a plan with no previous one is guessed braking the joints at w / brake_s
    max_plan_age: int = 3  # replanning periods a plan may be used after a failed or late solve
    live_replan_s: float = 0.04  # s: live, a replan at most this often (the planner process's period)
    live_chunk_iterations: int = 5  # live: iterations between two looks for a newer request (a new goal's
    # plans are sent after each: its first comes back within ~20 ms)
    live_init_reg: float = 1e-3  # live: FDDP's starting regularization for a new goal (its own, 1e-9, spends the
    # first 8 iterations raising it: measured in docs/benchmarks.md)
    stall_s: float = 2.0  # s without stall_angle of progress: planned afresh once, then the strokes (0: never)
    stall_angle: float = 0.02  # rad
    image_turn_angle: float = 0.5  # rad: visual servoing, an image target whose attitude (image_goal.py) is
    # farther than this is planned as a turn, then the image task finishes; a nearer one is the image task's alone
    image_residual: float = 0.01  # the feature error (normalized) a turn to the image target's attitude may leave
    # for it to be planned: a target no turn of the whole body reaches (90 deg about an optical axis that misses the
    # CoM leaves 0.077 on G1) is the image task's alone
    image_posture_tolerance: float = 0.1  # rad: the image task finishes a turn once the planned joints are this
    # close to q_d (and the attitude within finish_angle)
    model: str = "compiled"  # PLANNER_MODELS

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "model":
                if value not in PLANNER_MODELS:
                    raise ConfigError("mpc.model", f"{value!r} is not one of {', '.join(PLANNER_MODELS)}")
            elif f.type == "int":
                lowest = 0 if f.name == "max_plan_age" else 1
                if not isinstance(value, int) or isinstance(value, bool) or value < lowest:
                    raise ConfigError(f"mpc.{f.name}", f"must be an integer >= {lowest}, got {value!r}")
            else:
                check_float(f"mpc.{f.name}", value, minimum=0.0)
        if self.knot_dt <= 0.0 or self.knot_dt > 0.5:
            raise ConfigError("mpc.knot_dt", f"must be in (0, 0.5] s, got {self.knot_dt}")
        if self.horizon_s < 2 * self.knot_dt or self.horizon_s > 20.0:
            raise ConfigError("mpc.horizon_s", f"must hold at least two knots of {self.knot_dt} s, and at most 20 s")
        for name in ("speed_fraction", "accel_fraction"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ConfigError(f"mpc.{name}", f"must be in (0, 1], got {getattr(self, name)}")

    @property
    def knots(self) -> int:
        return max(2, round(self.horizon_s / self.knot_dt))

    @classmethod
    def from_dict(cls, values: dict[str, Any], source: str | None = None) -> PlannerSettings:
        """From a scenario's `[mpc]` table: unknown keys are refused, naming the key."""
        known = {f.name for f in dataclasses.fields(cls)}
        for key in values:
            if key not in known:
                raise ConfigError(f"mpc.{key}", f"unknown key (known: {', '.join(sorted(known))})", source)
        try:
            return cls(**values)
        except ConfigError as e:
            raise ConfigError(e.key, e.reason, source) from None
        except TypeError as e:  # a value of the wrong type that the checks above did not reach
            raise ConfigError("mpc", str(e), source) from None
