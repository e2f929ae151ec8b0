"""The sweep's plots (DIR/plots/, PNG and SVG) and DIR/report.md, from the results table alone."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import numpy as np

from app.record.figures import save_figure
from app.sweep.results import finite, read_sweep_json
from app.sweep.spec import target_rotation

TIME = "time_to_within_1_deg_s"
WORST = 5


def reproduce_command(base: str, overrides: list[str], out: str) -> str:
    """The `orbit-teleop run` command that runs one variant alone."""
    parts = ["orbit-teleop", "run", base, "--out", out]
    for o in overrides:
        parts += ["--set", o]
    return " ".join(shlex.quote(p) for p in parts)


def rotation_axis(rpy_deg) -> np.ndarray | None:
    """The unit axis of a target rotation (None for the identity)."""
    R = target_rotation(rpy_deg)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-9:
        return None
    if np.linalg.norm(w) < 1e-6:  # 180 deg: the axis from R + I
        B = R + np.eye(3)
        axis = B[:, int(np.argmax(np.linalg.norm(B, axis=0)))]
        return axis / np.linalg.norm(axis)
    return w / np.linalg.norm(w)


def lambert(axis: np.ndarray) -> tuple[float, float]:
    """Lambert azimuthal equal-area projection of a unit vector, centred on +z (the -z pole maps to radius 2)."""
    x, y, z = axis
    k = np.sqrt(2.0 / max(1e-12, 1.0 + z))
    return float(k * x), float(k * y)


def _orientation(rows: list[dict]) -> bool:
    return any(r.get(TIME) is not None or r.get("final_orientation_error_deg") is not None for r in rows)


def statistics(rows: list[dict]) -> dict[str, Any]:
    ok = [r for r in rows if r["status"] == "ok"]
    times = finite(r.get(TIME) for r in ok)
    dists = finite(r.get("min_capsule_distance_all_pairs_m") for r in ok)
    margins = finite(r["min_capsule_distance_all_pairs_m"] - r["safety_margin_m"] for r in ok
                     if r.get("min_capsule_distance_all_pairs_m") is not None and r.get("safety_margin_m") is not None)
    d_s = {r.get("safety_margin_m") for r in ok}
    return {
        "variants": len(rows),
        "ok": len(ok),
        "failed": len(rows) - len(ok),
        "reached": len(times),
        "reached_fraction": len(times) / len(rows) if rows else None,
        "median_time_s": float(np.median(times)) if times else None,
        "p95_time_s": float(np.percentile(times, 95)) if times else None,
        "worst_time_s": max(times) if times else None,
        "min_all_pairs_distance_m": min(dists) if dists else None,
        "safety_margin_m": d_s.pop() if len(d_s) == 1 else None,  # None when d_s is varied
        "min_distance_minus_d_s_m": min(margins) if margins else None,
    }


def write_plots(out: Path, rows: list[dict], vary_keys: list[str]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = Path(out) / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig, name: str) -> None:
        written.extend(save_figure(fig, plots, name))

    ok = [r for r in rows if r["status"] == "ok"]
    targeted = [r for r in ok if r.get("rotation_angle_deg") is not None]
    distinct = {tuple(r[c] for c in ("target_roll_deg", "target_pitch_deg", "target_yaw_deg")) for r in targeted}
    if len(distinct) > 1 and _orientation(targeted):  # a map of one target says nothing
        fig, ax = plt.subplots(figsize=(7, 4.5))
        reached = [r for r in targeted if r.get(TIME) is not None]
        cycles = [r.get("stroke_cycles") or 0 for r in reached]
        sc = ax.scatter([r["rotation_angle_deg"] for r in reached], [r[TIME] for r in reached], c=cycles,
                        cmap="viridis", s=18)
        fig.colorbar(sc, ax=ax, label="stroke cycles")
        missed = [r for r in targeted if r.get(TIME) is None]
        if missed:
            top = max([r[TIME] for r in reached], default=1.0) * 1.05
            ax.scatter([r["rotation_angle_deg"] for r in missed], [top] * len(missed), marker="x", color="red",
                       label=f"not within 1 deg ({len(missed)})")
            ax.legend(loc="upper left")
        ax.set_xlabel("target rotation angle (deg)")
        ax.set_ylabel("time to within 1 deg (s)")
        ax.set_title("time to target against the rotation angle")
        save(fig, "time_vs_angle")

        fig, ax = plt.subplots(figsize=(6, 6))
        pts, times, misses = [], [], []
        for r in targeted:
            axis = rotation_axis([r["target_roll_deg"], r["target_pitch_deg"], r["target_yaw_deg"]])
            if axis is None:
                continue
            (pts if r.get(TIME) is not None else misses).append(lambert(axis))
            if r.get(TIME) is not None:
                times.append(r[TIME])
        if pts:
            p = np.array(pts)
            sc = ax.scatter(p[:, 0], p[:, 1], c=times, cmap="plasma", s=22)
            fig.colorbar(sc, ax=ax, label="time to within 1 deg (s)", shrink=0.8)
        if misses:
            m = np.array(misses)
            ax.scatter(m[:, 0], m[:, 1], marker="x", color="red", s=30, label=f"not reached ({len(misses)})")
            ax.legend(loc="lower right")
        ring = np.linspace(0, 2 * np.pi, 200)
        for radius, style in ((2.0, "-"), (np.sqrt(2.0), ":")):
            ax.plot(radius * np.cos(ring), radius * np.sin(ring), "k" + style, lw=0.7)
        ax.set_aspect("equal")
        ax.set_xlim(-2.1, 2.1)
        ax.set_ylim(-2.1, 2.1)
        ax.set_title("attitude map: rotation axis (equal-area, +z at the centre,\n"
                     "dotted: the equator, rim: -z), coloured by time to target", fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        save(fig, "attitude_map")

    measured = [r for r in ok if r.get("min_capsule_distance_all_pairs_m") is not None]
    if measured:
        fig, ax = plt.subplots(figsize=(6, 4))
        d_s = statistics(measured)["safety_margin_m"]
        shift = 0.0 if d_s is not None else 1.0  # d_s varied: each run against its own
        dists = np.array([r["min_capsule_distance_all_pairs_m"] - shift * r["safety_margin_m"] for r in measured])
        ax.hist(dists * 1e3, bins=min(40, max(5, len(dists) // 3)), color="tab:blue")
        ref = 0.0 if d_s is None else d_s * 1e3
        ax.axvline(ref, color="k", ls="--", label="d_s" if d_s is None else f"d_s = {ref:g} mm")
        ax.axvline(ref - 1.0, color="r", ls=":", label="d_s - 1 mm")
        ax.legend()
        ax.set_xlabel("minimum distance over all non-adjacent capsule pairs" + (" minus d_s" if d_s is None else "")
                      + " (mm)")
        ax.set_ylabel("variants")
        save(fig, "min_distance_histogram")

    metric = TIME if _orientation(ok) else "final_feature_error"
    for key in vary_keys:
        col = f"vary.{key}"
        xs = [(r.get(col), r.get(metric), r.get("final_orientation_error_deg")) for r in ok]
        if not xs or not all(isinstance(x, (int, float)) for x, _, _ in xs):
            labels = sorted({str(x) for x, _, _ in xs})
            pos = {s: i for i, s in enumerate(labels)}
            xs = [(pos[str(x)], y, e) for x, y, e in xs]
        else:
            labels = None
        fig, ax = plt.subplots(figsize=(6, 4))
        if metric == TIME:
            hit = [(x, y) for x, y, _ in xs if y is not None]
            miss = [(x, e) for x, y, e in xs if y is None]
            if hit:
                ax.scatter(*zip(*hit, strict=True), s=18, label="time to within 1 deg (s)")
            if miss:
                ax.scatter(*zip(*miss, strict=True), marker="x", color="red", s=22,
                           label="not reached: final error (deg)")
            ax.set_ylabel("time to within 1 deg (s) / final error (deg)")
            ax.legend()
        else:
            ax.scatter([x for x, _, _ in xs], [y for _, y, _ in xs], s=18)
            ax.set_ylabel(metric)
        if labels is not None:
            ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
        ax.set_xlabel(key)
        save(fig, f"vary_{key.replace('.', '_')}")
    return written


def _fmt(value, unit: str = "", scale: float = 1.0, digits: int = 2) -> str:
    return "-" if value is None else f"{value * scale:.{digits}f}{unit}"


def write_report(out: Path, rows: list[dict]) -> Path:
    """DIR/report.md: the reached fraction, median and p95 times, the minimum distance, the worst five
    variants with the command that reproduces each."""
    meta = read_sweep_json(out)
    s = statistics(rows)
    base, overrides = meta["base_scenario"], meta["overrides"]
    lines = [f"# Sweep report: {Path(meta['sweep_file']).name}", "",
             f"- sweep file: `{meta['sweep_file']}`, base scenario: `{base}`",
             f"- orbit-teleop {meta['orbit_teleop_version']}, git {meta['git_revision']}",
             f"- variants: {s['variants']} recorded of {len(meta['ids'])}; ok {s['ok']}, failed {s['failed']}", ""]
    orientation = _orientation(rows)
    if orientation:
        frac = "-" if s["reached_fraction"] is None else f"{100 * s['reached_fraction']:.1f} %"
        lines += [
            "| figure | value |", "|---|---|",
            f"| reached (time_to_within_1_deg_s not null) | {s['reached']} / {s['variants']} ({frac}) |",
            f"| median time to within 1 deg | {_fmt(s['median_time_s'], ' s')} |",
            f"| p95 time to within 1 deg | {_fmt(s['p95_time_s'], ' s')} |",
            f"| worst time to within 1 deg (reached) | {_fmt(s['worst_time_s'], ' s')} |",
        ]
    else:
        lines += ["| figure | value |", "|---|---|"]
    lines += [f"| min distance over all pairs and runs | {_fmt(s['min_all_pairs_distance_m'], ' mm', 1e3)} "
              + (f"(d_s {_fmt(s['safety_margin_m'], ' mm', 1e3, 0)}) |" if s["safety_margin_m"] is not None
                 else "(d_s varied) |"),
              f"| min over runs of (that distance - d_s) | {_fmt(s['min_distance_minus_d_s_m'], ' mm', 1e3)} |", ""]

    def badness(r: dict) -> tuple:
        if r["status"] != "ok":
            return (3, 0.0)
        if orientation:
            t = r.get(TIME)
            return (2, r.get("final_orientation_error_deg") or 0.0) if t is None else (1, t)
        return (1, r.get("final_feature_error") or 0.0)

    worst = sorted(rows, key=badness, reverse=True)[:WORST]
    lines += ["## Worst variants", "",
              "Failed first, then not reached (by final error), then the slowest. Each command runs the variant "
              "alone, as the sweep ran it.", ""]
    for r in worst:
        if r["status"] != "ok":
            what = f"failed: {str(r.get('error')).splitlines()[0] if r.get('error') else ''}"
        elif orientation:
            what = (f"not within 1 deg, final error {_fmt(r.get('final_orientation_error_deg'), ' deg')}"
                    if r.get(TIME) is None else f"within 1 deg at {_fmt(r.get(TIME), ' s')}")
        else:
            what = f"final feature error {r.get('final_feature_error')}"
        angle = "" if r.get("rotation_angle_deg") is None else f", target rotation {r['rotation_angle_deg']:.1f} deg"
        command = reproduce_command(base, overrides[r["id"]], f"rerun/{r['id']}")
        lines += [f"- `{r['id']}`: {what}{angle}", "", "  ```", f"  {command}", "  ```", ""]
    plots = sorted(p.name for p in (Path(out) / "plots").glob("*.png"))
    if plots:
        lines += ["## Plots", ""] + [f"![{p}](plots/{p})" for p in plots] + [""]
    path = Path(out) / "report.md"
    path.write_text("\n".join(lines))
    return path
