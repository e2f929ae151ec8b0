"""`replay --verify`: re-run the controller from what a recording says and compare with what it recorded.

A headless run ("scenario") is re-run from its scenario data. A server session ("session") is rebuilt and fed
its accepted operator commands at the control steps where they took effect, stepping in between exactly as many
times as the recording did. The run is deterministic (fixed dt, no clock in the session, floats stored exactly),
so on the same machine and versions the trajectories are bit-identical; otherwise the largest difference is
reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config.scenario import parse_scenario
from app.planner.closed_loop import Answer
from app.planner.planner import Plan
from app.planner.recorded import RecordedPlans
from app.record.mcap_file import Recording, RecordingError
from app.record.metadata import git_revision
from app.record.records import StepRecord
from app.runner.run import ScenarioRunner
from app.server.commands import command_from_record
from app.server.session import TeleopSession

LOOP_ONLY = ("SetSpeed", "StartRecording", "StopRecording")  # the loop's own: pacing and files, not the motion


@dataclass
class Verification:
    steps_recorded: int
    steps_replayed: int
    identical: bool
    max_q_difference: float
    max_v_difference: float
    first_difference_step: int | None
    note: str = ""

    def describe(self) -> str:
        if self.identical:
            return f"identical: {self.steps_replayed} steps, q and v bit for bit"
        where = f", first at step {self.first_difference_step}" if self.first_difference_step is not None else ""
        return (f"DIFFERENT: {self.steps_replayed} steps replayed of {self.steps_recorded} recorded; max |dq| "
                f"{self.max_q_difference:.3e}, max |dv| {self.max_v_difference:.3e}{where}. {self.note}").strip()


def verify(rec: Recording) -> Verification:
    if not rec.steps:
        raise RecordingError(f"no control steps to compare ({rec.problem or 'the recording holds none'})")
    kind = rec.metadata.get("kind")
    if kind == "scenario":
        replayed = _replay_scenario(rec)
    elif kind == "session":
        replayed = _replay_session(rec)
    else:
        raise RecordingError(f"unknown recording kind {kind!r}")
    cut = rec.problem if not rec.complete else rec.metadata.get("recovered", "")
    result = _compare(rec.steps, replayed[: len(rec.steps)] if cut else replayed,
                      f"(incomplete recording: {cut})" if cut else "")
    changed = changed_robot_files(rec)
    if changed and not result.identical:
        result.note = (f"{result.note} The robot's {', '.join(changed)} differ from the recording's "
                       "(metadata robot_files): the re-run used today's.").strip()
    recorded, now = rec.metadata.get("git_revision", "unknown"), git_revision()
    if not result.identical and recorded != now:
        result.note = (f"{result.note} The code changed since the recording (recorded at {recorded}, "
                       f"re-run at {now}).").strip()
    return result


def changed_robot_files(rec: Recording) -> list[str]:
    """The robot configuration files that are not what the recording read (recordings before robot_files: none)."""
    from pathlib import Path

    from app.config.robot import load_robot_config
    from app.record.metadata import robot_files

    recorded = rec.metadata.get("robot_files")
    if recorded is None:
        return []
    now = robot_files(Path(load_robot_config(rec.metadata["robot"]).directory))
    return sorted(name for name in set(recorded) | set(now) if recorded.get(name) != now.get(name))


def recorded_core(metadata: dict) -> str:
    """The core a recording ran with; "python" for one that names none (recorded before the compiled core)."""
    return metadata.get("core") or metadata.get("settings", {}).get("core") or "python"


def _scenario(metadata: dict, data: dict):
    """The recorded scenario data, run with the recorded core."""
    return parse_scenario({**data, "core": recorded_core(metadata)}, source="recording")


def _replay_scenario(rec: Recording) -> list[StepRecord]:
    scenario = _scenario(rec.metadata, rec.metadata["scenario_data"])
    out: list[StepRecord] = []
    ScenarioRunner(scenario).run(observer=out.append)
    return out


def _replay_session(rec: Recording) -> list[StepRecord]:
    meta = rec.metadata
    before = meta.get("planner_answers_before", 0)
    if before:
        raise RecordingError(f"this recording began after the MPC planner had moved the robot ({before} answers of "
                             "its process since the robot was last at q_d, which the file does not hold): a replay "
                             "cannot rebuild where it began. Record from the session's start (serve --record "
                             "FILE) or right after a Reset")
    session: TeleopSession | None = None
    answers = recorded_answers(rec)

    def plans(robot, settings, d_s):
        return RecordedPlans(answers, lambda: session.advances)

    session = TeleopSession(_scenario(meta, meta["scenario_data"]),
                            use_scenario_target=bool(meta.get("use_scenario_target")), plans=plans)
    out: list[StepRecord] = []
    total = len(rec.steps)
    collect = False

    def step_to(n: int) -> bool:
        while session.steps < n and (not collect or len(out) < total):
            if not session.wants_step():
                return False
            session.advance()
            if collect:
                out.append(session.step_record())
        return True

    def feed(commands) -> bool:
        for c in commands:
            if not c["ok"] or c["name"] in LOOP_ONLY:
                continue
            if not step_to(c["step"]) or (collect and len(out) >= total):
                return False
            if c["name"] == "LoadScenario" and "scenario_data" in c["fields"]:
                session.load(_scenario(meta, c["fields"]["scenario_data"]))
            else:
                session.apply(command_from_record(c), c["sender"])
        return True

    # The state the recording began in: the commands since the loop started, and the steps up to then.
    if feed(meta.get("prelude", [])) and step_to(meta.get("start_step", 0)):
        collect = True
        feed(rec.commands)
        while len(out) < total and session.wants_step():
            session.advance()
            out.append(session.step_record())
    return out


def recorded_answers(rec: Recording) -> list[tuple[int, Answer]]:
    """The live planner's answers a session recording kept, by the session step they came in."""
    return [(e["step"], Answer(Plan.from_json(e["plan"]) if e["plan"] is not None else None, e["busy"],
                               e["health"])) for e in rec.plans]


def _compare(recorded: list[StepRecord], replayed: list[StepRecord], note: str) -> Verification:
    n = min(len(recorded), len(replayed))
    dq = dv = 0.0
    first = None
    for k in range(n):
        a, b = recorded[k], replayed[k]
        qa, qb = np.asarray(a.q), np.asarray(b.q)
        va, vb = np.asarray(a.v), np.asarray(b.v)
        if qa.shape != qb.shape or va.shape != vb.shape:
            return Verification(len(recorded), len(replayed), False, np.inf, np.inf, k + 1, "state sizes differ")
        if first is None and (not np.array_equal(qa, qb) or not np.array_equal(va, vb)):
            first = k + 1
        dq = max(dq, float(np.max(np.abs(qa - qb))))
        dv = max(dv, float(np.max(np.abs(va - vb))))
    identical = first is None and len(recorded) == len(replayed)
    if first is None and not identical:
        first = n + 1
        note = f"the two agree up to step {n}, then one of them ends. {note}".strip()
    return Verification(len(recorded), len(replayed), identical, dq, dv, first, note)
