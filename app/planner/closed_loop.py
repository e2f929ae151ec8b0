"""The planner in closed loop: a controller that tracks plans, over the stroke planner it falls back on.

`PlanningController` wraps a `ReorientingController` (either core) and steps like it. Every `replan_steps` control
steps it asks its plan source for a plan from the measured state (warm-started from the plan in force) and takes
the newest plan that came back; at every step the `PlanTracker` hands the plan's joint path to the core's stroke
task (level 1, the orientation task off) and the core's QP steps with every hard constraint in force (`A v = 0`,
the dampers, the limits): the plan proposes, the QP guarantees. Within `finish_angle` of the goal the one-shot task
finishes (orientation, then posture back to `q_d`). A late or failed solve keeps the last plan for up to
`max_plan_age` replanning periods; then today's strokes run until a solve succeeds (`status` says which). Plans
that bring the base no `stall_angle` closer to the target in `stall_s` are planned afresh once, then hand that
target to the strokes.

Plan sources: `InProcessPlans` solves at the request, in the control step (headless runs and sweeps: a run stays
deterministic); a planner process beside a live loop (`app.planner.process`) is asked once a step (`poll`), and
its plans come back later, computed from an older state (a plan is a function of absolute time); a recording's
answers are given back by `app.planner.recorded`.

In visual servoing a new image target is first turned into the base attitude whose camera sees it best
(`image_goal.py`, in the step: a fraction of a millisecond compiled). A turn larger than `image_turn_angle` to an
attitude that leaves at most `image_residual` is planned as above, ending with the joints at `q_d`, and the image
task finishes once both are reached; any other image target is the image task's alone, as with the strokes.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.control.protocol import DelegatingController
from app.control.reorient import ReorientingController
from app.planner.image_goal import ImageGoal, ImageGoalSolver
from app.planner.planner import Plan, Planner, planned_joints
from app.planner.tracker import PlanTracker

PREVIEW_KEPT_S = 0.1  # a recording keeps the plan's preview at most this often (a replay draws it)


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(Ra.T @ Rb)))


def plan_goal(R: np.ndarray, targets: list[np.ndarray], reach: float = np.pi) -> tuple[int, np.ndarray]:
    """Which of `targets` (waypoints, then the goal) to head for, and the attitude halfway along the way there.

    The way is the path from `R` through the targets; the farthest target at most `reach` along it is taken, so a
    180 deg turn is one plan and a 360 deg yaw goes round in a few. The halfway attitude is where the plan's chart
    is centred: it says which way to turn (a 180 deg turn's two ways are the same rotation's)."""
    points = [R, *targets]
    lengths = [_angle(a, b) for a, b in itertools.pairwise(points)]
    along = np.cumsum(lengths)
    i = max(0, int(np.searchsorted(along, reach + 1e-9, side="right")) - 1)
    half = 0.5 * along[i]
    k = int(np.searchsorted(along, half))  # the segment the halfway point falls on: points[k] -> points[k + 1]
    before = along[k - 1] if k > 0 else 0.0
    a, b = points[k], points[k + 1]
    s = (half - before) / lengths[k] if lengths[k] > 1e-12 else 0.0
    return i, a @ pin.exp3(s * pin.log3(a.T @ b))


@dataclass(frozen=True)
class PlanRequest:
    """What a plan is solved from: the measured state at time `t`, the attitude to head for, the plan in force."""

    t: float
    q: np.ndarray
    v: np.ndarray  # the last command (nv): the joints' velocities a plan starts from
    goal: np.ndarray  # 3 x 3, world
    warm: Plan | None
    anchor: np.ndarray  # halfway along the way to `goal` (where a new goal's chart is centred)
    posture: bool = False  # the goal holds at q_d only (an image target's attitude): the plan ends there


@dataclass(frozen=True)
class Answer:
    """What a live plan source says in one control step (its one look per step): the newest plan back (None:
    none), whether a request is being solved, and why plans cannot come ("" while they can). A live session's
    recording keeps every answer that is not the one before it with no plan, and its replay gives them back."""

    plan: Plan | None
    busy: bool
    health: str


NO_ANSWER = Answer(None, False, "")  # a source with nothing to say (headless: the plan comes from `take`)


class PlanSource:
    """Where plans come from: `request` one from a state, `take` the newest that came back (None: none since the
    last take). This base is a source whose plans come back at once (headless); `app.planner.process` has the
    live one, whose plans come back later and which the controller asks once a step (`poll`)."""

    deterministic = True  # plans come back in the step that requested them: a run re-runs bit for bit
    busy = False  # a request is being solved (the next waits until its plan is back)
    gone = False  # no plan will come again (the planner process died): `health` says why

    def poll(self) -> Answer:
        """A live source's answer for this step (`take`, `busy` and `health` at once)."""
        plan = self.take()
        return Answer(plan, self.busy, self.health())

    def replan_steps(self, dt: float, settings) -> int:
        """Control steps between two requests."""
        return settings.replan_steps

    def reset(self) -> None:
        pass

    def request(self, req: PlanRequest, urgent: bool = False) -> None:
        raise NotImplementedError

    def take(self) -> Plan | None:
        raise NotImplementedError

    def health(self) -> str:
        """"" while plans can come; else why not (the planner starting, or gone)."""
        return ""

    def close(self) -> None:
        pass


class InProcessPlans(PlanSource):
    """Solves each request at once, in the caller's step: deterministic, for headless runs."""

    def __init__(self, planner: Planner):
        self.planner = planner
        self._plan: Plan | None = None

    def reset(self) -> None:
        self.planner.reset()
        self._plan = None

    def request(self, req: PlanRequest, urgent: bool = False) -> None:
        self._plan = self.planner.plan(req.q, req.v, req.goal, req.t, warm=req.warm, anchor=req.anchor,
                                       posture=req.posture)

    def take(self) -> Plan | None:
        """The newest plan not taken yet (None: none came back since the last take: a late solve)."""
        plan, self._plan = self._plan, None
        return plan


@dataclass(frozen=True)
class PlannerStatus:
    """What the operator is shown of the planner, live."""

    state: str  # what the last step did: idle, waiting (for a goal's first plan), tracking, stale, fallback
    # (the strokes), finishing (the one-shot task)
    reason: str  # why no new plan is tracked: "", "late", "failed", "unsafe", or "stalled" (no progress)
    solve_ms: float  # the last plan's solve time
    iterations: int
    time_to_target_s: float | None  # predicted, from now (None: not within the horizon)
    plan_age: int  # replanning periods since the plan in force was solved
    switch_ms: float | None = None  # the last new goal: from its arrival to the first step tracking its plan
    gone: str = ""  # why the planner process is gone (the strokes drive until the session is reloaded)
    solves: int = 0  # plans back so far
    switches: int = 0  # new goals whose first plan was tracked so far (`switch_ms` is the last one's)


class PlanningController(DelegatingController):
    """The plan tracker over `strokes` (the stroke planner over a core), which it falls back on."""

    def __init__(self, strokes: ReorientingController, source, settings, dt: float | None = None):
        super().__init__(strokes)
        self.strokes = strokes
        self.source = source
        self.mpc = settings
        self.tracker = PlanTracker(settings, dt or strokes.settings.dt)
        self._goal = np.array(self.orientation.R_des, dtype=float)
        self._waypoints: list[np.ndarray] = []
        self.image_goals = ImageGoalSolver(self.robot, planned_joints(self.robot), settings.model == "compiled")
        self.image_goal: ImageGoal | None = None  # the last image target's attitude (visual servoing)
        self._points: np.ndarray | None = None  # the image target's points (world), as last measured
        self._image_target: np.ndarray | None = None
        self._image_pending = False  # a new image target, its attitude not solved yet
        self._kept_state: tuple | None = None  # (busy, health) of the last answer a recording kept
        self._previewed = -np.inf  # when a kept answer last carried the preview
        self._reset_run()
        self.solve_times: list[float] = []
        self.iterations: list[int] = []
        self.statuses: dict[str, int] = {}
        self.state_steps: dict[str, int] = {}
        self.late = 0
        self.stalls = 0
        self.switch_latencies: list[float] = []  # wall s from a new goal to the first step tracking a plan for it
        self.plan_min_distance = np.inf

    def _reset_run(self) -> None:
        self.finished = False
        self.reason = ""
        self._steps = 0
        self._next_replan = 0  # the step of the next solve: every replan_steps, and at once for a new goal
        self._urgent = True  # the next request is for a new goal: it supersedes any being solved
        self._owed = False  # a period went by while the planner was busy: a request as soon as it is free
        self._fresh = False  # a plan came back in this replanning period
        self._aged = False  # a bad plan aged the plan kept in this period
        self._switched_at: float | None = None  # wall clock of the last new goal, until a plan for it is tracked
        self._switching = False
        self._state = "idle"  # what the last step did (PlannerStatus.state)
        self._busy = False  # a live request is being solved, as this step's answer said
        self.answer: Answer | None = None  # a live source's answer in the last step
        self._fallback = False
        self._stalled = False  # the plans made no progress toward this target twice: the strokes take it
        self._restarts = 0  # cold restarts of the plan for this target
        self._progress = (np.inf, 0.0)  # (the least angle to the target so far, when it was reached)
        self.tracker.reset()
        self.source.reset()

    @property
    def plan(self):
        """The stroke planner's plan (the strokes run while falling back): what the runner and the UI list."""
        return self.strokes.plan

    @property
    def gaits(self):
        return self.strokes.gaits

    # --- commands ----------------------------------------------------------------------------------------------
    def _restart(self) -> None:
        self._reset_run()

    def _seeded(self) -> None:
        self._goal = self.orientation.R_des.copy()
        self._waypoints = []
        self.finished = True  # nothing to plan until a goal is set
        self._image_target = None  # the core's was seeded where the camera looks: nothing to turn for
        self._image_pending = False

    def set_feature_target(self, s_d, s_dot_d=None) -> None:
        """As the core's; a new image target is turned into the attitude it asks for (`image_goal.py`) at the next
        step that has the points: planned as a turn when that is farther than `image_turn_angle`."""
        super().set_feature_target(s_d, s_dot_d)
        s_d = np.array(s_d, dtype=float)
        if self._image_target is None or np.abs(self._image_target - s_d).max() > 1e-12:
            self._image_target = s_d
            self._image_pending = True

    def _aim_image(self, q, features) -> None:
        """The pending image target's attitude, from the points the camera measures now (or measured last, the
        board being fixed in the world): a turn to plan, or the image task's alone (a small turn, or a target that
        no turn of the whole body reaches: the image task's joints do better there than a turn to its nearest)."""
        if features is not None and features.all_visible:
            self._points = self.image_goals.points(q, features)
        if self._points is None:
            return  # no full view yet: the image task holds until the camera sees every point
        self._image_pending = False
        aim = self.image_goals.solve(q, self._points, self._image_target)
        self.image_goal = aim
        if aim.turn > self.mpc.image_turn_angle and aim.residual <= self.mpc.image_residual:
            self.set_orientation_target(aim.R)
        else:
            self._to_image_task()

    def _to_image_task(self) -> None:
        """The image task takes the target from this step (a turn in progress is dropped)."""
        self.finished = True
        self._leave_plan()
        self.tracker.reset()

    def set_orientation_target(self, R_des, waypoints=None) -> None:
        """As the stroke planner's: the same target again keeps the waypoints not yet passed; a new one re-plans."""
        self.strokes.set_orientation_target(R_des, waypoints)
        R_des = np.asarray(R_des, dtype=float)
        moved = _angle(self._goal, R_des) > 1e-9
        if waypoints is not None or moved:
            self._waypoints = [np.asarray(R, dtype=float) for R in (waypoints or [])]
        if moved or waypoints is not None:
            self.finished = False
            self._stalled = False
            self._restarts = 0
            self._progress = (np.inf, self._steps * self.settings.dt)
            self._next_replan = self._steps
            self._urgent = True
            self._switched_at = None
            self._switching = True  # the clock of `switch_ms` starts at the next step (a goal set while paused
            # waits for Start)
        self._goal = R_des.copy()

    # --- the step ----------------------------------------------------------------------------------------------
    def step(self, q, features=None, hold=False):
        strokes = self.strokes
        self.answer = None
        if self._image_pending and not hold and strokes.mode == "visual_servoing":
            self._aim_image(q, features)
        if hold or self.finished:
            if hold and not self.finished:
                self._leave_plan()
                self.tracker.reset()
                self._next_replan = self._steps  # a plan from where the robot comes to rest
                self._urgent = True
            elif self.finished and self._steps and not hold:
                self._count("finishing")
            return strokes.step(q, features, hold)
        if self._switching:
            self._switching = False
            self._switched_at = time.perf_counter()
        dt = self.settings.dt
        t = self._steps * dt
        self._steps += 1
        R = pin.Quaternion(q[3:7]).normalized().matrix()
        if self._waypoints:
            i, _ = plan_goal(R, [*self._waypoints, self._goal])
            if i > 0:
                self._progress = (np.inf, t)  # a waypoint passed: progress is measured toward the next
            self._waypoints = self._waypoints[i:]  # those passed are dropped, as the strokes drop them
        target = self._waypoints[0] if self._waypoints else self._goal
        to_target = _angle(R, target)
        if not self._waypoints and to_target <= self.mpc.finish_angle and self._in_posture(q):
            self.finished = True
            self._count("finishing")
            strokes.set_orientation_target(self._goal, [])  # the strokes' own waypoints may lag behind
            strokes._finish(q)
            return strokes.step(q, features, hold)
        self._watch_progress(to_target, t)
        if not self._stalled:
            self._exchange(target, lambda: PlanRequest(t, q.copy(), self.v_prev.copy(), target, self.tracker.plan,
                                                       plan_goal(R, [*self._waypoints, self._goal])[1],
                                                       strokes.mode == "visual_servoing"))
        if not self._stalled and self.tracker.apply(strokes.core, t):
            if self._fallback:
                self._leave_fallback()
            self._count(self.tracker.status)
            self.orientation.R_des = target
            return strokes.core.step(q, features, hold)  # the core's QP, without the strokes' own planning
        if not self._stalled and not self._fallback and self.tracker.plan is None and self.tracker.missed == 0 \
                and self._busy:  # live, the first plan of a goal is on its way: brake, do not start strokes
            self._count("waiting")
            return strokes.core.step(q, features, hold=True)
        if not self._fallback:  # today's strokes from here, on the waypoints not passed yet
            self._fallback = True
            strokes.set_orientation_target(self._goal, list(self._waypoints))
            self._leave_plan()
        self._count("fallback")
        return strokes.step(q, features, hold)

    def _in_posture(self, q) -> bool:
        """The finish may start: always for an attitude; for an image target's, with the planned joints back within
        `image_posture_tolerance` of `q_d` (only there does the attitude put the camera where the image asks)."""
        if self.strokes.mode != "visual_servoing":
            return True
        P = self.image_goals.planned
        return float(np.abs(q[7 + P] - self.robot.q_d[7 + P]).max()) <= self.mpc.image_posture_tolerance

    def _exchange(self, target: np.ndarray, request) -> None:
        """Requests and plans, once a step: a request every replanning period (at once for a new goal, `urgent`:
        it supersedes the one being solved); a period in which nothing came back while a request is being solved
        is late (the tracker ages its plan), and the next request goes out as soon as the planner is free. The
        newest plan back is offered to the tracker. Headless, a request's plan is back in the same step.
        `request()` makes the request (only when one goes out: most steps send none). A live plan that heads
        for another target than `target` (solved before the target changed) is dropped."""
        src, k = self.source, self._steps - 1
        live = not src.deterministic
        answer = src.poll() if live else NO_ANSWER  # everything a live source says this step
        self.answer = answer if live else None
        period = src.replan_steps(self.settings.dt, self.mpc)
        send = False
        if k >= self._next_replan:
            self._next_replan = k + period
            if (answer.busy or answer.health) and not self._urgent:
                if not self._fresh and answer.plan is None:  # nothing came back in this period
                    self._record(None, answer.health)
                    self.tracker.offer(None)
                self._owed = True
            else:
                send = True
            self._fresh = self._aged = False
        elif self._owed and not answer.busy and not answer.health:
            self._next_replan = k + period
            send = True
        if send:
            src.request(request(), urgent=self._urgent)
            self._urgent = self._owed = False
        self._busy = live and (answer.busy or send)
        plan = answer.plan if live else src.take()
        if plan is not None and live and _angle(plan.R_goal, target) > 1e-9:
            plan = None
        if plan is not None:
            self._fresh = True
            self._record(plan)
            if plan.status in ("failed", "unsafe") and self._aged:
                return  # a plan kept is aged once a period, however many bad ones come (a new goal's chunks)
            self._aged = plan.status in ("failed", "unsafe")
            if self.tracker.offer(plan) and self._switched_at is not None:
                self.switch_latencies.append(time.perf_counter() - self._switched_at)
                self._switched_at = None

    def _watch_progress(self, angle: float, t: float) -> None:
        """The plans stalled (a local minimum of the plan, or limits the QP holds): the angle to the target came
        no `mpc.stall_angle` closer in `mpc.stall_s`. The first time, the plan starts afresh (cold, its chart on
        the shortest way from here; its solve, in the same step, sets `reason`); the second, the strokes take this
        target (until a new one) and `reason` stays "stalled"."""
        best, since = self._progress
        if angle < best - self.mpc.stall_angle or not np.isfinite(best):
            self._progress = (angle, t)
        elif self.mpc.stall_s > 0.0 and t - since > self.mpc.stall_s and not self._stalled:
            self.stalls += 1
            self.reason = "stalled"
            if self._restarts == 0:  # once: planned afresh, cold, from a chart on the shortest way from here
                self._restarts += 1
                self.tracker.reset()
                self.source.reset()
                self._progress = (angle, t)
                self._next_replan = self._steps - 1
                self._urgent = True
            else:
                self._stalled = True

    def _leave_plan(self) -> None:
        """The stroke task was the plan's: the strokes plan afresh, from the one-shot task."""
        self.stroking = False

    def _leave_fallback(self) -> None:
        self._fallback = False
        self.strokes._reset_plan()  # the cycle in progress is dropped: the plan drives the stroke task now

    def _count(self, state: str) -> None:
        self.state_steps[state] = self.state_steps.get(state, 0) + 1
        self._state = state

    def _record(self, plan: Plan | None, health: str = "") -> None:
        if plan is None:
            self.late += 1
            self.reason = health or "late"
            return
        self.solve_times.append(plan.solve_time_s)
        self.iterations.append(plan.iterations)
        self.statuses[plan.status] = self.statuses.get(plan.status, 0) + 1
        self.reason = plan.status if plan.status in ("failed", "unsafe") else ""
        if plan.status not in ("failed", "unsafe"):  # the plans tracked
            self.plan_min_distance = min(self.plan_min_distance, plan.min_distance)

    # --- what is known of it -----------------------------------------------------------------------------------
    @property
    def status(self) -> PlannerStatus:
        plan = self.tracker.plan
        t = self._steps * self.settings.dt
        state = self._state if self._steps else "idle"
        ttt = None
        if plan is not None and plan.time_to_target_s is not None:
            ttt = max(0.0, plan.t0 + plan.time_to_target_s - t)
        last_ms = 1e3 * self.solve_times[-1] if self.solve_times else 0.0
        health = self.source.health()
        return PlannerStatus(state, self.reason or health, last_ms,
                             self.iterations[-1] if self.iterations else 0, ttt, self.tracker.missed,
                             1e3 * self.switch_latencies[-1] if self.switch_latencies else None,
                             health if self.source.gone else "", len(self.solve_times),
                             len(self.switch_latencies))

    def preview(self, count: int = 5) -> np.ndarray:
        """The base attitudes (count x 3 x 3, world) the plan in force predicts at knots spread evenly from now to
        where it reaches the target (or its horizon's end); empty with no plan in force. For display: knots, not
        interpolated (a snapshot at 100 Hz has no time for more)."""
        plan = self.tracker.plan
        if plan is None or self.finished or self._fallback:
            return np.zeros((0, 3, 3))
        now = (self._steps * self.settings.dt - plan.t0) / plan.knot_dt
        end = (plan.time_to_target_s if plan.time_to_target_s is not None else plan.duration) / plan.knot_dt
        if end <= now:
            return np.zeros((0, 3, 3))
        knots = np.ceil(now + (end - now) * np.arange(1, count + 1) / count).astype(int) - plan.first_knot
        return plan.attitudes[np.clip(knots, 0, len(plan.attitudes) - 1)]

    def recorded_answer(self) -> dict | None:
        """The last step's answer from a live source as a recording keeps it: whenever a plan came back, or busy
        or health changed since the last one kept (None otherwise). A plan is kept as the window of knots it can
        still be read at (`Plan.window`: the last step's time on, for as long as the tracker may keep it), with
        the attitudes its preview shows."""
        a = self.answer
        if a is None or (a.plan is None and (a.busy, a.health) == self._kept_state):
            return None
        self._kept_state = (a.busy, a.health)
        out = {"busy": a.busy, "health": a.health, "plan": None, "preview": None}
        if a.plan is not None:
            dt = self.settings.dt
            t = (self._steps - 1) * dt
            # the tracker drops a plan after max_plan_age periods without a better one, counted from the first
            # period's end: it is read for at most max_plan_age + 2 periods
            seconds = ((self.mpc.max_plan_age + 2) * self.source.replan_steps(dt, self.mpc) + 2) * dt
            out["plan"] = a.plan.window(t, seconds).to_json()
            if t - self._previewed >= PREVIEW_KEPT_S:  # for a replay's drawing only: 10 a second suffice
                out["preview"] = self.preview().tolist()
                self._previewed = t
        return out

    def keep_next_answer(self) -> None:
        """A recording starts: its first answer is kept whatever it says (the replay starts from nothing)."""
        self._kept_state = None
        self._previewed = -np.inf

    def health(self) -> str:
        """"" while plans can come; else why not (the planner process starting, or gone and why)."""
        return self.source.health()

    @property
    def plans_ahead(self) -> bool:
        """The planner shapes the motion toward a goal itself: an operator's goal is handed over as it is."""
        return True

    def close(self) -> None:
        self.source.close()

    def planner_summary(self) -> dict:
        """The planner's solve statistics, as `summary.json` carries them (timings in ms)."""
        st = np.array(self.solve_times) if self.solve_times else np.zeros(1)
        it = np.array(self.iterations) if self.iterations else np.zeros(1, dtype=int)
        return {"planner": "mpc", "planner_solves": len(self.solve_times), "planner_late": self.late,
                "planner_stalls": self.stalls,
                "planner_solve_ms_median": float(np.median(st) * 1e3),
                "planner_solve_ms_p99": float(np.percentile(st, 99) * 1e3),
                "planner_solve_ms_max": float(st.max() * 1e3),
                "planner_iterations_median": float(np.median(it)), "planner_iterations_max": int(it.max()),
                "planner_statuses": dict(self.statuses), "planner_steps": dict(self.state_steps),
                "planner_min_plan_distance_m": float(self.plan_min_distance)}
