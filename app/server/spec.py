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

    def build_session(self):
        from app.config.scenario import load_scenario
        from app.server.session import TeleopSession, default_scenario

        if self.scenario is not None:
            scenario = load_scenario(self.scenario, list(self.overrides))
            if scenario.robot != self.robot:
                raise ConfigError("--robot", f"{self.scenario} is a scenario for {scenario.robot!r}, not "
                                             f"{self.robot!r}")
            return TeleopSession(scenario, use_scenario_target=True)
        return TeleopSession(default_scenario(self.robot, list(self.overrides)))


def check_speed(value, error: type[InputError] = ConfigError) -> float:
    """Simulation time per wall-clock time: `--speed` at the command line, `SetSpeed` (`error=Refusal`) at run
    time."""
    return check_float("speed", value, positive=True, minimum=0.01, maximum=100.0, error=error)
