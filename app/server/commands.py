"""What a UI, a test or a script may ask of the server loop. Commands are plain data (picklable across the
process boundary); the session validates them when it applies them, between two control steps, and every
refusal comes back as a `Reply` naming the value that was wrong."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config.errors import Refusal


@dataclass(frozen=True)
class Start:
    """Run: step the controller at the loop rate on simulation time."""


@dataclass(frozen=True)
class Pause:
    """Freeze simulation time where it is."""


@dataclass(frozen=True)
class Stop:
    """Decelerate to rest within the limits, then wait paused (shown as stopped) with the targets seeded from the
    rest state."""


@dataclass(frozen=True)
class Reset:
    """Back to `q_d` at rest, paused, targets seeded from there."""


@dataclass(frozen=True)
class Step:
    """While paused: advance `n` control steps."""

    n: int = 1


@dataclass(frozen=True)
class SetMode:
    mode: str  # "base_orientation" or "visual_servoing"


@dataclass(frozen=True)
class SetController:
    name: str  # "hierarchy" or "placo"


@dataclass(frozen=True)
class SetPlanner:
    name: str  # "strokes", "mpc" or "none": how large turns are planned (orientation modes)


@dataclass(frozen=True)
class SetSimulation:
    name: str  # "kinematic" or "dynamic"


@dataclass(frozen=True)
class SetFeatureSource:
    name: str  # "projected" or "rendered"


@dataclass(frozen=True)
class SetOrientationTarget:
    """Desired base orientation in the world, as roll, pitch, yaw (rad): `R = rpyToMatrix(rpy)`."""

    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class SetFeatureTarget:
    """Desired image points, normalized coordinates (N x 2)."""

    s_d: np.ndarray


@dataclass(frozen=True)
class SetGains:
    lambda_: float | None = None
    k_posture: float | None = None
    d_s: float | None = None


@dataclass(frozen=True)
class SetSpeed:
    """Simulation time per wall-clock time (1 = real time)."""

    factor: float


@dataclass(frozen=True)
class LoadScenario:
    """A scenario file's mode, controller, settings, board and target; paused, at `q_d`."""

    path: str


@dataclass(frozen=True)
class TakeControl:
    """The sender becomes the operator, if nobody else is. Other clients are read-only meanwhile."""


@dataclass(frozen=True)
class ReleaseControl:
    pass


@dataclass(frozen=True)
class ClientGone:
    """The sender disconnected: if it held control, the robot stops (decelerates to rest) and waits; a browser
    that asked for control gets it."""


@dataclass(frozen=True)
class RequestControl:
    """A watcher asks for control: granted at once if nobody holds it, otherwise the operator is asked (it passes
    by itself when the operator leaves, or is idle for `control_idle_s`: the app then sends `GrantControl`)."""


@dataclass(frozen=True)
class GrantControl:
    """The operator (or the local process) hands control to `to` (default: the browser that asked); the robot
    comes to rest first, as when control is released."""

    to: str = ""
    reason: str = ""


@dataclass(frozen=True)
class DenyControl:
    """The operator keeps control: the pending request is dropped."""


@dataclass(frozen=True)
class SetControlIdle:
    """How long (s) the operator may be idle before a pending request takes control."""

    seconds: float


@dataclass(frozen=True)
class StartRecording:
    """Record from now on into the loop's record directory (`name`: a file name, default session-<time>.mcap).
    The recording carries the commands since the loop started, so a replay can rebuild the state it began in."""

    name: str = ""


@dataclass(frozen=True)
class StopRecording:
    pass


COMMANDS = {c.__name__: c for c in (Start, Pause, Stop, Reset, Step, SetMode, SetController, SetPlanner,
                                     SetSimulation, SetFeatureSource, SetOrientationTarget, SetFeatureTarget,
                                     SetGains, SetSpeed,
                                     LoadScenario, TakeControl, ReleaseControl, ClientGone, RequestControl,
                                     GrantControl, DenyControl, SetControlIdle, StartRecording, StopRecording)}


@dataclass(frozen=True)
class Envelope:
    """A command as it crosses the process boundary: who sent it, and an id to answer."""

    id: int
    command: object
    sender: str = ""


@dataclass(frozen=True)
class Reply:
    id: int
    ok: bool
    message: str = ""
    sender: str = ""


def as_finite(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Raises a Refusal naming `name` unless `value` is a finite array (of `shape`)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise Refusal(name, f"expected numbers, got {value!r}") from None
    if shape is not None and arr.shape != shape:
        raise Refusal(name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise Refusal(name, f"must be finite numbers, got {arr.tolist()}")
    return arr


def command_from_record(rec: dict):
    """The command a `CommandRecord` describes, for a replay."""
    cls = COMMANDS.get(rec["name"])
    if cls is None:
        raise ValueError(f"unknown command {rec['name']!r}")
    fields = dict(rec["fields"])
    if rec["name"] == "SetFeatureTarget":
        fields["s_d"] = np.asarray(fields["s_d"], dtype=float)
    if rec["name"] == "SetOrientationTarget":
        fields["rpy"] = tuple(fields["rpy"])
    return cls(**fields)
