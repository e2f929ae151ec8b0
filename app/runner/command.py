"""`orbit-teleop run`: a scenario headless, to `summary.json` and `trajectory.npz` (and a recording), with a
progress bar and a one-line summary."""

from __future__ import annotations

import sys
from pathlib import Path

from app.config.errors import ConfigError
from app.config.scenario import load_scenario
from app.runner.run import RunResult, ScenarioRunner, write_outputs

BAR_WIDTH = 30


def _progress(name: str, quiet: bool):
    terminal = sys.stderr.isatty()

    def progress(k: int, n: int) -> None:
        """A bar redrawn every 1 % on a terminal; in a log (CI, a pipe), one line every 10 %."""
        if quiet or (k % max(1, n // (100 if terminal else 10)) and k != n):
            return
        done = int(BAR_WIDTH * k / n)
        line = f"  {name} [{'#' * done}{'.' * (BAR_WIDTH - done)}] {100 * k // n:3d}%"
        if terminal:
            print(f"\r{line}", end="\n" if k == n else "", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    return progress


def run_command(path: str, overrides: list[str], out: str, record: str | None = None,
                compare_dynamics: bool = False, quiet: bool = False) -> int:
    scenario = load_scenario(path, overrides)
    if compare_dynamics and scenario.sim != "kinematic":
        raise ConfigError("--compare-dynamics", 'runs the scenario kinematically first: it needs sim = "kinematic"')
    runner = ScenarioRunner(scenario)
    recording = None
    if record:
        from app.record.metadata import session_metadata

        meta = session_metadata("scenario", runner.robot.config, scenario.data, scenario.settings,
                                scenario_name=scenario.name)
        try:
            recording = _Recording(record, meta)
        except OSError as e:
            raise ConfigError("--record", f"cannot write {record}: {e.strerror or e}") from None
    try:
        result = runner.run(_progress(scenario.name, quiet), observer=recording.step if recording else None)
    finally:
        if recording is not None:
            recording.close()
    if compare_dynamics:
        from app.runner.compare import compare_dynamics as compare

        result.summary.update(compare(runner.robot, result.q, result.v, scenario.dt, scenario.physics_dt,
                                      scenario.core))
    try:
        write_outputs(result, Path(out))
    except OSError as e:
        raise ConfigError("--out", f"cannot write {out}: {e.strerror or e}") from None
    print(summary_line(scenario.name, result, out))
    if recording is not None and recording.error:
        raise ConfigError("--record", f"{record}: {recording.error}; the run went on without it and wrote {out}")
    return 0


class _Recording:
    """`run --record`'s file: a write that fails (a full disk) ends the recording, not the run, whose summary and
    trajectory are still written; the error is reported at the end."""

    def __init__(self, path: str, metadata: dict):
        from app.record.mcap_file import SessionWriter

        self.writer = SessionWriter(path, metadata)
        self.error = ""

    def step(self, record) -> None:
        if self.writer is None:
            return
        try:
            self.writer.step(record)
        except OSError as e:
            self._failed(e)

    def _failed(self, e: OSError, closing: bool = False) -> None:
        writer, self.writer = self.writer, None
        self.error = (e.strerror or str(e)).lower()
        try:
            if closing:
                raise e
            writer.close()
            self.error += " (what was written before is closed with its index)"
        except OSError:
            self.error += f" (what was written before is readable: `orbit-teleop recover {writer.path}` indexes it)"

    def close(self) -> None:
        if self.writer is not None:
            try:
                self.writer.close()
                self.writer = None
            except OSError as e:
                self._failed(e, closing=True)


def summary_line(name: str, result: RunResult, out: str) -> str:
    s = result.summary
    if "final_orientation_error_deg" in s:
        err = f"orientation error {s['final_orientation_error_deg']:.3f} deg"
    else:
        err = f"feature error {s['final_feature_error']:.2e} (from {s['initial_feature_error']:.2e})"
    lines = [
        f"{name}: {err} after {s['duration_s']:g} s | min distance {s['min_capsule_distance_m'] * 1e3:.1f} mm"
        f" (d_s {s['safety_margin_m'] * 1e3:.0f}) | |Av| max {s['max_momentum_residual']:.1e} | qp failures "
        f"{s['qp_failures']} | relaxations {s['constraint_relaxations']} | step {s['step_time_ms_median']:.3f} ms"
        f" median -> {out}"]
    if "kinematic_dynamic_gap_deg" in s:
        lines.append(f"  dynamics: kinematic/dynamic base gap {s['kinematic_dynamic_gap_deg']:.1e} deg at the end |"
                     f" momentum drift {s['dynamic_linear_momentum_drift']:.1e} kg m/s,"
                     f" {s['dynamic_angular_momentum_drift']:.1e} kg m^2/s")
    if s.get("features_lost"):
        lines.append(f"  camera: {'; '.join(s['features_lost'])} ({s['features_lost_steps']} steps held)")
    return "\n".join(lines)
