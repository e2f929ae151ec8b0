"""What the loop process builds and how it paces: the one value both sides of the process boundary share."""

from __future__ import annotations

from dataclasses import dataclass

from app.config.errors import ConfigError, InputError
from app.config.fields import check_float

STARTUP_ID = 0  # the reply id of the loop's start (or its failure to start)


@dataclass(frozen=True)
class LoopSpec:
    """What the loop process builds: the robot, a scenario file (or the default interactive one), its
    overrides, and the pace."""

    robot: str = "g1"
    scenario: str | None = None
    overrides: tuple[str, ...] = ()
    speed: float = 1.0
    publish_hz: float = 100.0  # snapshots at most this often (also after every command and on pausing)
    detail_hz: float = 30.0  # snapshots with the capsule view and active constraints at most this often (the UI's)
    timing_window: int = 1000  # periods kept for the statistics
    max_lag_periods: int = 5
    raise_priority: bool = True
    record_dir: str | None = None  # where StartRecording writes; None: recording off
    record_path: str | None = None  # record from the start into this file (its directory is the record dir)
    control_idle_s: float = 60.0  # an operator idle this long loses control to a browser that asked for it

    def build_session(self):
        from app.config.scenario import load_scenario
        from app.server.session import TargetLimits, TeleopSession, default_scenario

        limits = TargetLimits(control_idle_s=check_control_idle(self.control_idle_s))
        if self.scenario is not None:
            scenario = load_scenario(self.scenario, list(self.overrides))
            if scenario.robot != self.robot:
                raise ConfigError("--robot", f"{self.scenario} is a scenario for {scenario.robot!r}, not "
                                             f"{self.robot!r}")
            return TeleopSession(scenario, limits=limits, use_scenario_target=True)
        return TeleopSession(default_scenario(self.robot, list(self.overrides)), limits=limits)


def check_control_idle(value) -> float:
    """`serve --control-idle`: the range the Settings field takes (a pause to think keeps control)."""
    from app.server.control import IDLE_RANGE_S

    return check_float("--control-idle", value, minimum=IDLE_RANGE_S[0], maximum=IDLE_RANGE_S[1])


def check_speed(value, error: type[InputError] = ConfigError) -> float:
    """Simulation time per wall-clock time: `--speed` at the command line, `SetSpeed` (`error=Refusal`) at run
    time."""
    return check_float("speed", value, positive=True, minimum=0.01, maximum=100.0, error=error)
