"""What the server loop publishes after a control step: everything a UI draws or a recorder keeps, as plain
data (numpy arrays and numbers), so that observers never reach into the controller."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class CapsuleView:
    a: np.ndarray  # K x 3 segment ends in the world
    b: np.ndarray
    radius: np.ndarray  # K
    pairs: np.ndarray  # P x 2 capsule indices
    d: np.ndarray  # P surface distances, m
    close: np.ndarray  # indices of pairs closer than d_activation
    p_i: np.ndarray  # their closest points
    p_j: np.ndarray

    @classmethod
    def at(cls, capsules, model, data, q: np.ndarray, d_activation: float) -> CapsuleView:
        """The capsules at `q` (exact numpy geometry, for display only: off the control step's path)."""
        import pinocchio as pin

        pin.forwardKinematics(model, data, q)
        a, b = capsules.world_segments(data)
        pd = capsules.distances(a, b)
        close = np.flatnonzero(pd.d < d_activation)
        return cls(a=a, b=b, radius=capsules.radius.copy(), pairs=capsules.pairs.copy(), d=pd.d, close=close,
                   p_i=pd.p_i[close], p_j=pd.p_j[close])

    def capsule_min_distance(self) -> np.ndarray:
        """Per capsule, the smallest distance over the pairs it is in (inf when in none)."""
        out = np.full(len(self.radius), np.inf)
        np.minimum.at(out, self.pairs[:, 0], self.d)
        np.minimum.at(out, self.pairs[:, 1], self.d)
        return out


@dataclass
class LoopTiming:
    """The loop's own period statistics over its recent window (wall clock)."""

    rate_hz: float = 0.0
    speed: float = 1.0
    period_ms_median: float = 0.0
    period_ms_p99: float = 0.0
    overruns: int = 0  # steps in the window that started more than one period after they were due
    real_time_factor: float = 0.0  # simulation time per wall-clock time while running
    priority: str = "normal"  # the loop process's scheduling priority
    step_ms_median: float = 0.0  # the whole session step: advance, recording and publishing
    step_ms_p99: float = 0.0
    controller_ms_median: float = 0.0  # the controller's step alone, as `bench` times it


@dataclass(frozen=True)
class PlannerView:
    """The MPC planner, live: what it does (state, and why no new plan is tracked), its last solve, its predicted
    time to the target, and the base attitudes its plan predicts ahead (for `Show plan`)."""

    state: str  # idle, waiting, tracking, stale, fallback, finishing
    reason: str  # "", late, failed, unsafe, stalled, "planner starting", or why the planner process is gone
    solve_ms: float
    iterations: int
    time_to_target_s: float | None
    switch_ms: float | None  # the last new goal: from its arrival to the first step tracking its plan
    gone: str  # why the planner process is gone ("" while it lives): the strokes drive
    solves: int  # plans back so far
    switches: int  # new goals whose first plan was tracked so far
    attitudes: np.ndarray  # k x 3 x 3, world: the plan's base attitude at k times ahead, up to the target

    @classmethod
    def of(cls, controller) -> PlannerView | None:
        """The view of a planning controller (None for the others)."""
        status = getattr(controller, "status", None)
        if status is None or not hasattr(controller, "preview"):
            return None
        return cls(status.state, status.reason, status.solve_ms, status.iterations, status.time_to_target_s,
                   status.switch_ms, status.gone, status.solves, status.switches, controller.preview())

    def describe(self) -> str:
        """One line for the status panel."""
        text = self.state + (f" ({self.reason})" if self.reason else "")
        if self.time_to_target_s is not None and self.state in ("tracking", "stale"):
            text += f", ~{self.time_to_target_s:.1f} s to target"
        if self.iterations:
            text += f"; solve {self.solve_ms:.0f} ms, {self.iterations} it"
        return text


@dataclass
class Snapshot:
    t: float
    steps: int
    dt: float
    run_state: str  # paused, running or stopping (braking to rest)
    mode: str
    controller: str
    robot: str
    scenario: str
    q: np.ndarray
    v: np.ndarray
    goal_rpy: np.ndarray  # the operator's goal, world roll/pitch/yaw (rad)
    target_rpy: np.ndarray  # the rate-limited target the controller tracks
    orientation_error: float  # rad, base to goal
    s: np.ndarray  # current image points (normalized)
    s_visible: np.ndarray
    s_goal: np.ndarray
    s_cmd: np.ndarray
    feature_error: float
    momentum_norm: float  # |h| of the integrated step
    momentum_residual: float  # |A(q) v| of the command
    min_distance: float
    qp_status: str
    relaxed: tuple[str, ...]
    active: tuple[str, ...]
    stalled: str
    step_ms: float
    gains: dict[str, float]
    message: str
    operator: str  # the client holding control, "" if none
    recording: str  # the file being recorded, "" if none
    board: np.ndarray
    sim: str = "kinematic"
    feature_source: str = "projected"
    q_pred: np.ndarray | None = None  # the kinematic prediction of the dynamic simulation
    prediction_gap: float = 0.0  # rad, simulated base orientation to the prediction's
    camera_image: bytes | None = None  # the last rendered frame, JPEG
    camera_frame: int = 0  # frames rendered so far: the image changed when this did
    camera_message: str = ""  # lost markers
    strokes: str = ""  # the reorientation in progress: gait, cycles done and left, time to target
    recording_error: str = ""  # why the last recording failed (the recorder died, the disk filled), "" if it did not
    stopped: str = ""  # paused by a Stop: what it did ("stopped: at rest after 0.06 s of braking"), "" otherwise
    control_request: str = ""  # a watcher that asked for control, "" if none
    control_idle_s: float = 60.0  # how long the operator may be idle before a pending request takes control
    recording_queued: int = 0  # items the loop has queued for the recorder so far (they stop when it fails)
    capsules: CapsuleView | None = None
    planner: str = "strokes"  # how large turns are planned: strokes, mpc or none
    plan: PlannerView | None = None  # the MPC planner's, when it plans
    timing: LoopTiming = field(default_factory=LoopTiming)
    seq: int = 0  # incremented by the loop at every publication
    wall_time: float = 0.0  # time.time() at publication, for latency measurements
    last_command_id: int = 0  # the newest command applied before this snapshot's step
