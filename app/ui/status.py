"""What the panel shows of a snapshot, as text and plot data: the status fields with their units and tooltips, the
one-line banner at the top, and the plots' series. Plain functions of the snapshot (no viser), so that tests read
exactly what a browser is given."""

from __future__ import annotations

import html
from typing import NamedTuple

import numpy as np

from app.server.snapshot import Snapshot

# (label, tooltip). Labels carry their units; long values (QP status, strokes) wrap over several lines.
STATUS_FIELDS = (
    ("Run state", "paused (time frozen), running, stopping (braking to rest within the joint limits) or stopped "
                  "(at rest after Stop; time frozen, the targets where the robot came to rest)"),
    ("Recording", "the file being recorded, in full, or why the last recording failed"),
    ("Orientation error (deg)", "angle between the base and the target orientation"),
    ("Feature error (normalized)", "|s - s_d| over the image points, in normalized image coordinates (x/z, y/z); "
                                   "'-' outside visual servoing"),
    ("Image goal", "whether the desired image points are a view the robot can take (the board as its camera would "
                   "see it after turning): if not, the servoing stops short"),
    ("Momentum |h| (kg m^2/s)", "norm of the centroidal momentum of the last step: it stays zero, the robot turns "
                                "by moving its limbs"),
    ("Min distance (mm)", "closest pair of collision capsules (surface to surface); the dampers hold it above d_s"),
    ("QP status", "ok, relaxed (which constraints were relaxed) or hold; the constraints binding now"),
    ("Strokes", "a reorientation by cyclic limb strokes: the gait, cycles done and left, time to the target"),
    ("MPC plan", "the MPC planner: waiting (for a goal's first plan), tracking, stale (a late, failed or unsafe "
                "solve: the last plan kept), fallback (the strokes drive) or finishing; the predicted time to the "
                "target and the last solve"),
    ("Camera", "what the head camera sees: projected (no image) or rendered, and markers lost"),
    ("Dynamic vs prediction (deg)", "with the dynamic simulation: the simulated base against the kinematic "
                                    "prediction"),
    ("Input to motion (ms)", "from a browser input (a target, a drag, Start) reaching the server to the first frame "
                             "sent in which the robot moves; this page then takes one of its frames to draw it"),
    ("Step time (ms)", "the controller's last step (wall clock)"),
    ("Real-time factor", "simulation time per wall-clock time while running"),
    ("Loop period p99 (ms)", "99th percentile of the control loop's period (wall clock)"),
    ("Simulation time (s)", "the session's clock: it stands still while paused or stopped"),
)
MULTILINE = ("QP status", "Strokes", "MPC plan", "Recording", "Image goal")

class Plot(NamedTuple):
    """A plot: its series' key, its title (with the unit), the smallest span its y axis shows, whether that span
    starts at zero, and the factor from SI to the plotted unit. A value at numerical noise (a momentum of 1e-14) is
    drawn flat at zero, not as an oscillation filling the plot; uPlot labels ticks to 3 decimals, so a span keeps
    its ticks at 0.001 or more apart (the momentum is plotted in 1e-6 kg m^2/s)."""

    key: str
    title: str
    min_span: float
    from_zero: bool
    factor: float = 1.0


PLOTS = (Plot("feature_error", "Feature error |s - s_d| (normalized)", 0.02, True),
         Plot("orientation_error_deg", "Orientation error (deg)", 1.0, True),
         Plot("momentum", "Momentum |h| (1e-6 kg m^2/s)", 1.0, True, 1e6),
         Plot("min_distance_mm", "Min capsule distance (mm)", 20.0, False),
         Plot("prediction_gap_deg", "Dynamic vs kinematic base (deg)", 0.05, True))
PLOT_WINDOW_S = 20.0


def add_plots(gui, visible=lambda key: True) -> dict:
    """One uPlot per plot of PLOTS, keyed by its series (the live panel and the replay draw the same ones); the
    third series is invisible: its values hold the y axis to the plot's smallest span."""
    import viser.uplot as uplot

    return {plot.key: gui.add_uplot(
        (np.zeros(2), np.zeros(2), np.ones(2)),
        (uplot.Series(label="t (s)"), uplot.Series(label=plot.title, stroke="red"),
         uplot.Series(label="", stroke="rgba(0,0,0,0)", width=0, points={"show": False})),
        title=plot.title, scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)},
        legend={"show": False}, aspect=2.0, visible=visible(plot.key))
        for plot in PLOTS}


def run_state(snap: Snapshot, fault: str = "") -> str:
    if fault:
        return "gone: " + fault
    state = "stopped" if snap.run_state == "paused" and snap.stopped else snap.run_state
    return state + (f" ({snap.scenario})" if snap.scenario != "interactive" else "")


def recording(snap: Snapshot) -> str:
    if snap.recording_error:
        return f"failed: {snap.recording_error}"
    return snap.recording or "off"


def status_values(snap: Snapshot, image_goal: str = "-", latency_ms: float | None = None,
                  fault: str = "") -> dict[str, str]:
    active = ", ".join(snap.active[:4]) + (" ..." if len(snap.active) > 4 else "")
    qp = f"relaxed: {', '.join(snap.relaxed)}" if snap.relaxed else snap.qp_status
    qp += f"; binding: {active}" if active else ""
    servoing = snap.mode == "visual_servoing"
    return {
        "Run state": run_state(snap, fault),
        "Recording": recording(snap),
        "Orientation error (deg)": f"{np.degrees(snap.orientation_error):.3f}",
        "Feature error (normalized)": f"{snap.feature_error:.2e}" if servoing else "-",
        "Image goal": image_goal if servoing else "-",
        "Momentum |h| (kg m^2/s)": f"{snap.momentum_norm:.1e}",
        "Min distance (mm)": f"{snap.min_distance * 1e3:.1f}" if np.isfinite(snap.min_distance) else "-",
        "QP status": qp,
        "Strokes": snap.strokes or "-",
        "MPC plan": snap.plan.describe() if snap.plan is not None else "-",
        "Camera": (snap.camera_message or "all 4 markers found") if snap.feature_source == "rendered"
        else "projected (no image)",
        "Dynamic vs prediction (deg)": f"{np.degrees(snap.prediction_gap):.4f}" if snap.sim == "dynamic" else "-",
        "Input to motion (ms)": "-" if latency_ms is None else f"{latency_ms:.0f}",
        "Step time (ms)": f"{snap.step_ms:.2f}",
        "Real-time factor": f"{snap.timing.real_time_factor:.2f}" if snap.run_state == "running" else "-",
        "Loop period p99 (ms)": f"{snap.timing.period_ms_p99:.2f}",
        "Simulation time (s)": f"{snap.t:.2f}",
    }


COLORS = {"running": "#2b8a3e", "stopping": "#e67700", "stopped": "#c92a2a", "paused": "#495057", "gone": "#c92a2a"}


def banner_parts(snap: Snapshot, fault: str = "") -> list[str]:
    """The banner's items, most urgent first: the run state (and how a Stop ended), a stall or limit, the
    recording."""
    state = run_state(snap, fault).split(" ")[0].rstrip(":")
    parts = [("ROBOT GONE: " + fault) if fault else state.upper()]
    if not fault and state == "stopped":
        parts[0] += " " + snap.stopped.removeprefix("stopped").strip(": ")
    if snap.plan is not None and snap.plan.gone:
        parts.append(f"PLANNER GONE: {snap.plan.gone}; the strokes drive")
    if snap.stalled:
        parts.append(snap.stalled)
    elif snap.relaxed:
        parts.append("relaxed: " + ", ".join(snap.relaxed))
    if snap.recording_error:
        parts.append("recording failed: " + snap.recording_error)
    elif snap.recording:
        parts.append("REC " + snap.recording.rsplit("/", 1)[-1])
    return [p.strip() for p in parts]


def banner_html(snap: Snapshot, fault: str = "") -> str:
    """One line at the top of the panel, coloured by the run state; the whole text in its tooltip."""
    parts = banner_parts(snap, fault)
    state = "gone" if fault else run_state(snap).split(" ")[0]
    text = " · ".join(parts)
    return (f'<div title="{html.escape(text)}" style="background:{COLORS.get(state, "#495057")};color:white;'
            'padding:6px 10px;border-radius:4px;font-weight:600;white-space:nowrap;overflow:hidden;'
            f'text-overflow:ellipsis">{html.escape(text)}</div>')


def plot_data(t: np.ndarray, y: np.ndarray, plot: Plot, window_s: float = PLOT_WINDOW_S
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """A plot's arrays: time, the series (in the plot's unit), and an invisible series that holds the y axis to a
    sensible range (at least the plot's span, from zero or about the data). Samples that are not finite are left
    out: one NaN sent to uPlot turns its whole scale to NaN, and the plot stops drawing. None when fewer than two
    samples are left."""
    keep = np.isfinite(y) & (t >= (t[-1] if len(t) else 0.0) - window_s)
    x, v = t[keep], plot.factor * y[keep]
    min_span, from_zero = plot.min_span, plot.from_zero
    if len(x) < 2:
        return None
    lo, hi = float(v.min()), float(v.max())
    if from_zero:
        lo, hi = 0.0, max(hi, min_span)
    elif hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    bounds = np.full(len(x), hi)
    bounds[0] = lo
    return x, v, bounds


def plot_visible(key: str, snap: Snapshot | None) -> bool:
    """The feature error only in visual servoing, the prediction gap only with the dynamic simulation."""
    if snap is None:
        return key not in ("feature_error", "prediction_gap_deg")
    if key == "feature_error":
        return snap.mode == "visual_servoing"
    if key == "prediction_gap_deg":
        return snap.sim == "dynamic"
    return True
