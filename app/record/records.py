"""What is recorded: one `StepRecord` per control step and one `CommandRecord` per operator command, as plain
data. JSON on disk; Python's float repr round-trips exactly, so replays compare bit for bit."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np


def pack_step(scalars: tuple, arrays: tuple) -> tuple:
    """A step record in the compact form the loop queues to the recorder (`StepRecord.unpack` reads it): its
    values in `StepRecord._SCALARS` and `_ARRAYS` order, the arrays (float64, or None) in one buffer, since
    pickling many small arrays costs the loop several times more. The loop packs each step straight from the
    session, without building the record."""
    shapes = tuple([None if a is None else a.shape for a in arrays])
    return (*scalars, shapes, np.concatenate([a for a in arrays if a is not None], axis=None).tobytes())


@dataclass
class StepRecord:
    step: int  # steps done after this one (1 for the first)
    t: float  # simulation time after the step, s
    q: list[float]  # Pinocchio order, base quaternion x, y, z, w
    v: list[float]  # base linear, base angular (LOCAL), joints
    mode: str
    run_state: str
    qp_status: str
    orientation_error: float  # rad, to the goal in force
    feature_error: float
    momentum_norm: float  # |h| of the integrated step
    momentum_residual: float  # |A(q) v| of the command
    min_distance: float
    step_ms: float
    relaxed: list[str] = field(default_factory=list)
    active_pairs: list[str] = field(default_factory=list)
    goal_rpy: list[float] | None = None  # orientation goal, world roll/pitch/yaw
    target_rpy: list[float] | None = None  # the rate-limited target the controller tracked
    s: list[list[float]] | None = None  # current image points (normalized)
    s_goal: list[list[float]] | None = None
    s_cmd: list[list[float]] | None = None
    sim: str = "kinematic"
    prediction_gap: float = 0.0  # rad, dynamic simulation's base to the kinematic prediction's
    q_pred: list[float] | None = None  # the kinematic prediction (dynamic simulation only)
    camera_message: str = ""  # lost markers of the rendered camera

    def to_json(self) -> dict:
        """Arrays (the loop hands over numpy copies: cheaper to pickle across the queue) become lists here, in
        the recorder."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for key, value in d.items():
            if isinstance(value, np.ndarray):
                d[key] = value.tolist()
            elif isinstance(value, (np.floating, np.integer)):
                d[key] = value.item()
        for key in ("min_distance", "orientation_error", "feature_error"):
            if not np.isfinite(d[key]):
                d[key] = None  # JSON has no inf; None reads back as inf
        return d

    _ARRAYS = ("q", "v", "goal_rpy", "target_rpy", "s", "s_goal", "s_cmd", "q_pred")
    _SCALARS = ("step", "t", "mode", "run_state", "qp_status", "orientation_error", "feature_error", "momentum_norm",
                "momentum_residual", "min_distance", "step_ms", "relaxed", "active_pairs", "sim", "prediction_gap",
                "camera_message")

    @classmethod
    def unpack(cls, packed: tuple) -> StepRecord:
        *scalars, shapes, buffer = packed
        flat = np.frombuffer(buffer, dtype=float)
        arrays, i = {}, 0
        for key, shape in zip(cls._ARRAYS, shapes, strict=True):
            if shape is None:
                arrays[key] = None
                continue
            n = int(np.prod(shape))
            arrays[key] = flat[i:i + n].reshape(shape).copy()
            i += n
        return cls(**dict(zip(cls._SCALARS, scalars, strict=True)), **arrays)

    @classmethod
    def from_json(cls, d: dict) -> StepRecord:
        d = dict(d)
        for key in ("min_distance", "orientation_error", "feature_error"):
            if d.get(key) is None:
                d[key] = float("inf")
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass
class CommandRecord:
    """An operator command as the loop applied it: at `step` (the steps done when it took effect)."""

    step: int
    t: float
    wall_time: float
    sender: str
    name: str
    fields: dict
    ok: bool
    message: str

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def command_fields(command) -> dict:
    """A command's fields as JSON values (arrays as nested lists)."""
    if not dataclasses.is_dataclass(command):
        return {"repr": repr(command)}
    out = {}
    for f in dataclasses.fields(command):
        value = getattr(command, f.name)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, tuple):
            value = [float(x) if isinstance(x, (np.floating, float)) else x for x in value]
        elif isinstance(value, np.floating):
            value = float(value)
        out[f.name] = value
    return out
