"""A live session's plans given back from its recording, so that `replay --verify` re-runs it bit for bit."""

from __future__ import annotations

import dataclasses

from app.planner.closed_loop import NO_ANSWER, Answer, PlanRequest, PlanSource
from app.planner.planner import Plan


class RecordedPlans(PlanSource):
    """A live session's plans, given back as its recording kept them (`replay --verify`): at each step the answer
    the planner process gave then. `events`: (step, Answer), the step being the session's `advances` in the step
    it came in; between two, no plan and the last one's busy and health. `steps()`: the session's `advances` (the
    step under way counted)."""

    deterministic = False

    def __init__(self, events: list[tuple[int, Answer]], steps):
        self._events = {step: answer for step, answer in events}
        self._steps = steps
        self._last = NO_ANSWER

    def request(self, req: PlanRequest, urgent: bool = False) -> None:
        pass

    def replan_steps(self, dt: float, settings) -> int:
        return max(1, round(settings.live_replan_s / dt))

    def poll(self) -> Answer:
        answer = self._events.get(self._steps())
        if answer is None:
            return dataclasses.replace(self._last, plan=None)
        self._last = answer
        return answer

    def take(self) -> Plan | None:
        return None

    def health(self) -> str:
        return self._last.health

