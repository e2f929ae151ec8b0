"""The MCAP layout of a session, and its writer and tolerant reader.

Channels (JSON messages, JSON schemas, log time = simulation time in ns):
- one message per control step on each of `/robot/state` (q, v, mode, run state), `/robot/targets` (the
  orientation goal and the rate-limited target), `/camera/features` (current and desired image points),
  `/metrics` (errors, momentum, minimum distance, QP status, step time) and `/collision/active_pairs`, each
  stamped with the step; the reader joins them back into one `StepRecord` per step;
- `/operator/command`: every command the loop received, when and at which step it took effect, and its reply;
- `/planner/answer`: with the MPC planner live, what its process answered in a step, whenever a plan came back
  or whether it was busy or alive changed: the plan as the knots the controller could still read (a window of a
  fraction of a second, see `Plan.window`) and the attitudes its preview drew; `replay --verify` gives them back;
- `/tf`: the floating base pose as a `foxglove.FrameTransform` (world -> base), at every step;
- `/tf_tree`: the robot's transform tree (world -> root link, and parent -> child link for every joint) as a
  `foxglove.FrameTransforms`, at `TREE_HZ`, so Foxglove shows every link frame moving.
A metadata record `orbit-teleop` holds the robot, scenario, settings, package versions and git revision.

Crash safety: the writer finishes the chunk in progress and flushes the file at least every `flush_s` seconds of
wall-clock time and every `flush_s` seconds of simulation time, so a killed process loses at most that much, and
a file cut anywhere keeps all but its last chunk (a headless run goes many times faster than real time: by wall
clock alone it would be one chunk); `recover` rewrites such a file with its summary and index.
"""

from __future__ import annotations

import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from app.record.records import CommandRecord, StepRecord

STEP_TOPIC = "/robot/state"
TARGETS_TOPIC = "/robot/targets"
FEATURES_TOPIC = "/camera/features"
METRICS_TOPIC = "/metrics"
PAIRS_TOPIC = "/collision/active_pairs"
COMMAND_TOPIC = "/operator/command"
PLAN_TOPIC = "/planner/answer"
TF_TOPIC = "/tf"
TREE_TOPIC = "/tf_tree"
TREE_HZ = 25.0  # the whole tree at the control rate would triple the file
METADATA_NAME = "orbit-teleop"
PROFILE = "orbit-teleop"

_NUMBERS = {"type": "array", "items": {"type": ["number", "null"]}}
_POINTS = {"type": ["array", "null"], "items": {"type": "array", "items": {"type": "number"}}}
_STEP_FIELDS = {
    "step": {"type": "integer"}, "t": {"type": "number"}, "q": _NUMBERS, "v": _NUMBERS,
    "mode": {"type": "string"}, "run_state": {"type": "string"}, "qp_status": {"type": "string"},
    "orientation_error": {"type": ["number", "null"]}, "feature_error": {"type": ["number", "null"]},
    "momentum_norm": {"type": "number"}, "momentum_residual": {"type": "number"},
    "min_distance": {"type": ["number", "null"]}, "step_ms": {"type": "number"},
    "relaxed": {"type": "array", "items": {"type": "string"}},
    "active_pairs": {"type": "array", "items": {"type": "string"}},
    "goal_rpy": {"type": ["array", "null"]}, "target_rpy": {"type": ["array", "null"]},
    "s": _POINTS, "s_goal": _POINTS, "s_cmd": _POINTS,
    "sim": {"type": "string"}, "prediction_gap": {"type": "number"}, "q_pred": {"type": ["array", "null"]},
    "camera_message": {"type": "string"},
}
# Each control step is one message on each of these channels, every one stamped with `step` and `t`.
STEP_CHANNELS = {
    STEP_TOPIC: ("orbit_teleop.RobotState", ("q", "v", "mode", "run_state", "sim", "q_pred")),
    TARGETS_TOPIC: ("orbit_teleop.Targets", ("goal_rpy", "target_rpy")),
    FEATURES_TOPIC: ("orbit_teleop.ImageFeatures", ("s", "s_goal", "s_cmd", "camera_message")),
    METRICS_TOPIC: ("orbit_teleop.Metrics", ("orientation_error", "feature_error", "momentum_norm",
                                             "momentum_residual", "min_distance", "qp_status", "step_ms", "relaxed",
                                             "prediction_gap")),
    PAIRS_TOPIC: ("orbit_teleop.ActivePairs", ("active_pairs",)),
}
STEP_SCHEMAS = {topic: {"title": title, "type": "object", "required": ["step", "t", *keys],
                        "properties": {k: _STEP_FIELDS[k] for k in ("step", "t", *keys)}}
                for topic, (title, keys) in STEP_CHANNELS.items()}
_ALL_STEP_KEYS = frozenset(k for _, keys in STEP_CHANNELS.values() for k in keys)
COMMAND_SCHEMA = {
    "title": "orbit_teleop.CommandRecord",
    "type": "object",
    "properties": {
        "step": {"type": "integer"}, "t": {"type": "number"}, "wall_time": {"type": "number"},
        "sender": {"type": "string"}, "name": {"type": "string"}, "fields": {"type": "object"},
        "ok": {"type": "boolean"}, "message": {"type": "string"},
    },
}
# Foxglove's own JSON schema, as @foxglove/schemas 2.1.0 publishes it (MIT), so its 3D panel takes `/tf` as it is.
TF_SCHEMA = json.loads((Path(__file__).parent / "schemas" / "foxglove.FrameTransform.json").read_text())
TREE_SCHEMA = json.loads((Path(__file__).parent / "schemas" / "foxglove.FrameTransforms.json").read_text())


class RecordingError(ValueError):
    """A file that is not a readable Orbit Teleop recording; the message says what is wrong with it."""


PLAN_SCHEMA = {
    "title": "orbit_teleop.PlannerAnswer",
    "type": "object",
    "required": ["step", "t", "busy", "health", "plan"],
    "properties": {
        "step": {"type": "integer"}, "t": {"type": "number"}, "busy": {"type": "boolean"},
        "health": {"type": "string"}, "plan": {"type": ["object", "null"]},
        "preview": {"type": ["array", "null"]},
    },
}


class SessionWriter:
    def __init__(self, path: str | Path, metadata: dict, flush_s: float = 1.0, chunk_size: int = 4 << 20):
        self._tree = None
        if "robot" in metadata:
            from app.record.link_tree import LinkTree

            self._tree = LinkTree.for_robot(metadata["robot"])
        self._tree_sample = -1
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="orbit-teleop")
        self._channels = {}
        topics = [*STEP_SCHEMAS.items(), (COMMAND_TOPIC, COMMAND_SCHEMA), (PLAN_TOPIC, PLAN_SCHEMA),
                  (TF_TOPIC, TF_SCHEMA)]
        for topic, schema in topics + ([(TREE_TOPIC, TREE_SCHEMA)] if self._tree else []):
            sid = self._writer.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        self._writer.add_metadata(METADATA_NAME, {"json": json.dumps(metadata)})
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self._last_flush_t = 0.0  # simulation time of the last flush
        self._last_step_t = 0.0
        self._seq = 0
        self.steps = 0
        self._writer.flush()

    def _add(self, topic: str, t: float, payload: dict) -> None:
        ns = round(t * 1e9)
        self._seq += 1
        self._writer.add_message(self._channels[topic], log_time=ns, publish_time=ns, sequence=self._seq,
                                 data=json.dumps(payload, allow_nan=False).encode())

    def step(self, rec: StepRecord) -> None:
        self._last_step_t = rec.t
        d = rec.to_json()
        for topic, (_, keys) in STEP_CHANNELS.items():
            self._add(topic, rec.t, {"step": d["step"], "t": d["t"], **{k: d[k] for k in keys}})
        ns = round(rec.t * 1e9)
        q = rec.q
        self._add(TF_TOPIC, rec.t, {
            "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
            "parent_frame_id": "world", "child_frame_id": "base",
            "translation": {"x": q[0], "y": q[1], "z": q[2]},
            "rotation": {"x": q[3], "y": q[4], "z": q[5], "w": q[6]},
        })
        sample = int(rec.t * TREE_HZ + 1e-6)
        if self._tree is not None and sample != self._tree_sample:
            self._tree_sample = sample
            self._add(TREE_TOPIC, rec.t, self._tree.message(q, ns))
        self.steps += 1
        self._last_flush_t = min(self._last_flush_t, rec.t)  # a session's Reset starts its clock again
        if rec.t - self._last_flush_t >= self._flush_s:
            self._flush()
        else:
            self.maybe_flush()

    def command(self, rec: CommandRecord) -> None:
        self._add(COMMAND_TOPIC, rec.t, rec.to_json())
        self.maybe_flush()

    def plan(self, event: dict) -> None:
        self._add(PLAN_TOPIC, event["t"], event)
        self.maybe_flush()

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_s:
            self._flush()

    def _flush(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()
        self._last_flush_t = self._last_step_t

    def close(self) -> None:
        """Writes the summary and index and closes the file; the file is closed even when that fails (a full disk:
        then the error is raised, and what was flushed stays readable and `orbit-teleop recover` can index it)."""
        if self._file.closed:
            return
        try:
            self._writer.finish()
        finally:
            try:
                self._file.close()
            except OSError:
                pass  # the buffered tail could not be written either: finish() already raised why


@dataclass
class Recording:
    metadata: dict
    steps: list[StepRecord]
    commands: list[dict]
    complete: bool  # the file had its summary (closed properly)
    problem: str = ""  # what was wrong, if it is not complete
    other_topics: dict[str, int] = field(default_factory=dict)
    plans: list[dict] = field(default_factory=list)  # the live planner's answers (PLAN_TOPIC), in step order


def read_recording(path: str | Path) -> Recording:
    """Everything readable in `path`. A file cut short (killed writer) yields what was flushed, with `complete`
    False and `problem` saying so; a file that is not an Orbit Teleop MCAP raises RecordingError."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise RecordingError(f"{path}: cannot read: {e.strerror or e}") from None
    if not data.startswith(b"\x89MCAP0\r\n"):
        raise RecordingError(f"{path}: not an MCAP file (bad magic)")
    metadata, commands, plans, other = None, [], [], {}
    # A step's messages come one after the other, `/robot/state` first: they are joined in that order (not by
    # step number, which a session's Reset starts again).
    parts: list[dict] = []
    complete, problem = True, ""
    channels: dict[int, Channel] = {}
    reader = StreamReader(io.BytesIO(data), skip_magic=False, validate_crcs=True)  # damaged data is not data
    try:
        for record in reader.records:
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                topic = channels[record.channel_id].topic if record.channel_id in channels else "?"
                try:
                    payload = json.loads(record.data)
                except ValueError:
                    problem = problem or f"a message on {topic} is not JSON"
                    continue
                if topic in STEP_CHANNELS:
                    if topic == STEP_TOPIC or not parts or parts[-1].get("step") != payload.get("step"):
                        parts.append(payload)
                    else:
                        parts[-1].update(payload)
                elif topic == COMMAND_TOPIC:
                    commands.append(payload)
                elif topic == PLAN_TOPIC:
                    plans.append(payload)
                else:
                    other[topic] = other.get(topic, 0) + 1
            elif type(record).__name__ == "Metadata" and record.name == METADATA_NAME:
                metadata = json.loads(record.metadata.get("json", "{}"))
            elif type(record).__name__ == "Footer":
                break
    except Exception as e:  # a damaged chunk fails deep in the decoder (zstd, struct, ...): keep what came before
        steps = _whole_steps(parts)
        complete = False
        name = type(e).__name__
        why = {"EndOfFile": "cut short", "CRCValidationError": "a chunk fails its checksum"}.get(
            name, f"{name}: {e}" if str(e) else name)
        problem = f"the file ends early or is damaged after {len(steps)} steps ({why})"
    else:
        steps = _whole_steps(parts)
    if complete and not data.endswith(b"\x89MCAP0\r\n"):
        complete = False
        problem = problem or f"the file has no summary (the writer did not close it); {len(steps)} steps readable"
    if metadata is None:
        raise RecordingError(f"{path}: an MCAP file without Orbit Teleop metadata (not a session recording)")
    return Recording(metadata, steps, commands, complete, problem, other, plans)


def _whole_steps(parts: list[dict]) -> list[StepRecord]:
    """The steps whose every channel was read (a cut file may end within a step: its last step is dropped)."""
    return [StepRecord.from_json(d) for d in parts if _ALL_STEP_KEYS <= d.keys()]


def rewrite(rec: Recording, out: str | Path) -> None:
    """`rec` as a complete file `out`. Its metadata says if it was recovered and why, so that `verify` compares
    the prefix the file holds."""
    metadata = dict(rec.metadata)
    if not rec.complete:
        metadata["recovered"] = rec.problem
    writer = SessionWriter(out, metadata, flush_s=3600.0)
    cmds = sorted(rec.commands, key=lambda c: c["t"])
    k = p = 0
    for step in rec.steps:
        while k < len(cmds) and cmds[k]["t"] <= step.t:
            writer.command(CommandRecord(**cmds[k]))
            k += 1
        writer.step(step)
        while p < len(rec.plans) and rec.plans[p]["t"] <= step.t:  # a step's answer follows its record
            writer.plan(rec.plans[p])
            p += 1
    for c in cmds[k:]:
        writer.command(CommandRecord(**c))
    for plan in rec.plans[p:]:
        writer.plan(plan)
    writer.close()


def check_indexed(path: str | Path) -> int:
    """The message count from the file's summary (raises if it has none): what a seeking reader sees."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise RecordingError(f"{path}: no summary")
    return summary.statistics.message_count


def open_recording(path: str | Path, doing: str, warn=None) -> Recording:
    """A recording for a command: a file that is not one is a ConfigError naming it, an incomplete one a warning
    (`warn(message)`) that says what is done with what is readable."""
    from app.config.errors import ConfigError

    try:
        rec = read_recording(path)
    except RecordingError as e:
        raise ConfigError("FILE", str(e)) from None
    if not rec.complete and warn is not None:
        warn(f"{path}: {rec.problem}; {doing} what is readable")
    return rec
