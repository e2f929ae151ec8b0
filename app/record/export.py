"""`orbit-teleop export`: what people want to look at from a recording — CSV time series and PNG/SVG plots
(the feature error norm as in the paper's Fig. 2b, the base orientation error, the momentum norm, the minimum
capsule distance, the joint positions within their limits)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from app.record.figures import save_figure
from app.record.mcap_file import Recording

SERIES = ("t", "orientation_error_deg", "feature_error", "momentum_norm", "momentum_residual", "min_distance_mm",
          "step_ms", "qp_status", "run_state", "mode")


def time_series(rec: Recording) -> dict[str, np.ndarray]:
    steps = rec.steps
    out = {
        "t": np.array([s.t for s in steps]),
        "orientation_error_deg": np.degrees([s.orientation_error for s in steps]),
        "feature_error": np.array([s.feature_error for s in steps]),
        "momentum_norm": np.array([s.momentum_norm for s in steps]),
        "momentum_residual": np.array([s.momentum_residual for s in steps]),
        "min_distance_mm": 1e3 * np.array([s.min_distance for s in steps]),
        "step_ms": np.array([s.step_ms for s in steps]),
        "qp_status": np.array([s.qp_status for s in steps]),
        "run_state": np.array([s.run_state for s in steps]),
        "mode": np.array([s.mode for s in steps]),
        "q": np.array([np.asarray(s.q, dtype=float) for s in steps]),
        "prediction_gap_deg": np.array([np.degrees(s.prediction_gap) if s.sim == "dynamic" else np.nan
                                        for s in steps]),
    }
    return out


def _cell(column: str, value, mode: str) -> str:
    """A CSV cell: floats exactly (repr), the time to the ns; an error that does not apply in the step's mode (the
    feature error outside visual servoing, the orientation error in it) is left empty, not 0."""
    if column == ("orientation_error_deg" if mode == "visual_servoing" else "feature_error"):
        return ""
    if column == "t":
        return repr(round(float(value), 9))
    return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)


def write_csv(rec: Recording, path: Path, joint_names: list[str]) -> None:
    ts = time_series(rec)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*SERIES, "base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw",
                    *[f"q_{n}" for n in joint_names]])
        for k in range(len(ts["t"])):
            mode = ts["mode"][k]
            w.writerow([_cell(c, ts[c][k], mode) for c in SERIES] + [repr(float(x)) for x in ts["q"][k]])


def write_plots(rec: Recording, out: Path, robot, d_s: float) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ts = time_series(rec)
    t = ts["t"]
    written = []

    def save(fig, name: str) -> None:
        written.extend(save_figure(fig, out, name))

    vs = ts["mode"] == "visual_servoing"
    if vs.any():  # an error plot only for a mode the recording was in: an empty plot reads as a perfect error
        fig, ax = plt.subplots(figsize=(6, 3.2))
        ax.plot(t, np.where(vs, ts["feature_error"], np.nan), color="tab:red")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(r"$\|s - s_d\|$ (normalized image coordinates)")
        ax.set_title("Feature error norm (cf. Fig. 2b)")
        ax.grid(alpha=0.3)
        save(fig, "feature_error")

    if not vs.all():
        fig, ax = plt.subplots(figsize=(6, 3.2))
        ax.plot(t, np.where(~vs, ts["orientation_error_deg"], np.nan), color="tab:blue")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("deg")
        ax.set_title("Base orientation error")
        ax.grid(alpha=0.3)
        save(fig, "orientation_error")

    def positive(x: np.ndarray) -> np.ndarray:  # zeros have no place on a log axis: gaps, not a floor
        return np.where(x > 0.0, x, np.nan)

    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.semilogy(t, positive(ts["momentum_norm"]), label="|h| of the integrated step")
    ax.semilogy(t, positive(ts["momentum_residual"]), label="|A(q) v| of the command", alpha=0.7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("norm of [kg m/s; kg m$^2$/s]")
    ax.set_title("Centroidal momentum")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "momentum")

    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(t, ts["min_distance_mm"], color="tab:green", label="min capsule distance")
    ax.axhline(1e3 * d_s, color="tab:red", ls="--", label=f"d_s = {1e3 * d_s:g} mm")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mm")
    ax.set_title("Minimum capsule distance")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "min_distance")

    lim = robot.limits
    q = ts["q"][:, 7:]
    lo, hi = robot.model.lowerPositionLimit[7:], robot.model.upperPositionLimit[7:]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, (q - lo) / (hi - lo), lw=0.8)
    margin = (lim.q_lower - lo) / (hi - lo)
    ax.axhline(float(np.min(margin)), color="k", ls=":", lw=0.8)
    ax.axhline(float(1 - np.min(margin)), color="k", ls=":", lw=0.8)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position in range (0 = lower, 1 = upper)")
    ax.set_title(f"Joint positions within their limits ({q.shape[1]} joints; dotted: the margin)")
    ax.grid(alpha=0.3)
    save(fig, "joint_positions")
    return written


def export(rec: Recording, out: Path) -> list[Path]:
    from app.model.robot_model import RobotModel

    out.mkdir(parents=True, exist_ok=True)
    robot = RobotModel.load(rec.metadata["robot"])
    write_csv(rec, out / "time_series.csv", robot.joint_names)
    d_s = float(rec.metadata.get("settings", {}).get("d_s", 0.03))
    return [out / "time_series.csv", *write_plots(rec, out, robot, d_s)]
