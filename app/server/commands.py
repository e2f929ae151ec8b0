"""What a UI, a test or a script may ask of the server loop. Commands are plain data (picklable across the
process boundary); the session validates them when it applies them, between two control steps, and every
refusal comes back as a `Reply` naming the value that was wrong."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Start:
    """Run: step the controller at the loop rate on simulation time."""


@dataclass(frozen=True)
class Pause:
    """Freeze simulation time where it is."""


@dataclass(frozen=True)
class Stop:
    """Decelerate to rest within the limits, then wait paused with the targets seeded from the rest state."""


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
    """The sender disconnected: if it held control, the robot stops (decelerates to rest) and waits."""


@dataclass(frozen=True)
class StartRecording:
    """Record from now on into the loop's record directory (`name`: a file name, default session-<time>.mcap).
    The recording carries the commands since the loop started, so a replay can rebuild the state it began in."""

    name: str = ""


@dataclass(frozen=True)
class StopRecording:
    pass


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
    """Raises a ConfigError naming `name` unless `value` is a finite array (of `shape`)."""
    from app.config.errors import ConfigError

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(name, f"expected numbers, got {value!r}") from None
    if shape is not None and arr.shape != shape:
        raise ConfigError(name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(name, f"must be finite numbers, got {arr.tolist()}")
    return arr
