"""The MPC planner measured against today's strokes: `bench --mpc` and the offline runs behind docs/benchmarks.md.

    orbit-teleop bench --mpc [--json] [--set KEY=VALUE]    # solve time per replan (median, p99), iterations
    python -m app.bench.mpc turns [--only roll_180] [--skip-strokes] [--set mpc.KEY=VALUE] [--out FILE.jsonl]
    python -m app.bench.mpc report SWEEP_OUT_DIR            # an SO(3) sweep varied over planner: the bounds
    python -m app.bench.mpc rates                           # the two rates per body axis (issue 20, point 6)
    python -m app.bench.mpc reach VS_SCENARIO [--starts 6]  # the least feature error any configuration reaches

Every run is a scenario run (`ScenarioRunner`) with `planner` set, in-process and deterministic (the plan is
solved every `mpc.replan_steps` control steps, in the step). `turns`: 180 deg pitch and roll, 90 deg about each of
+-x, +-y, +-z. `report` reads what `orbit-teleop sweep sweeps/g1_so3_planners.toml --out DIR` wrote and pairs each
attitude's runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from app.config.paths import SCENARIOS_DIR

BASE = "sweeps/bases/g1_base_orientation.toml"
KEYS = ("time_to_within_1_deg_s", "final_orientation_error_deg", "min_capsule_distance_all_pairs_m",
        "max_integrated_angular_momentum", "max_integrated_linear_momentum", "joint_limit_violations",
        "velocity_limit_violations", "acceleration_limit_violations", "qp_failures", "safety_margin_m")
TURNS = {"pitch_180": (str(SCENARIOS_DIR / "g1_reorient_pitch_180.toml"), None),
         "roll_180": (str(SCENARIOS_DIR / "g1_reorient_roll_180.toml"), None),
         "+x_90": (BASE, [90.0, 0.0, 0.0]), "-x_90": (BASE, [-90.0, 0.0, 0.0]), "+y_90": (BASE, [0.0, 90.0, 0.0]),
         "-y_90": (BASE, [0.0, -90.0, 0.0]), "+z_90": (BASE, [0.0, 0.0, 90.0]), "-z_90": (BASE, [0.0, 0.0, -90.0])}
# bench --mpc: turns that replan through a whole large turn, a goal switch at a waypoint among them.
BENCH_TURNS = ("pitch_180", "roll_180", "+x_90")


def run_one(path: str, rpy: list[float] | None, planner: str, overrides: list[str] = (),
            duration_s: float | None = None) -> dict:
    """One scenario run with `planner`: the summary's figures, the wall time and, with "mpc", the solves."""
    from app.config.scenario import load_scenario
    from app.runner.run import ScenarioRunner

    sets = [f'planner="{planner}"', *overrides]
    if duration_s is not None:
        sets.append(f"duration_s={duration_s!r}")
    if rpy is not None:
        sets.append(f"target.base_rpy_deg={[float(a) for a in rpy]!r}")
    runner = ScenarioRunner(load_scenario(path, sets))
    start = time.perf_counter()
    result = runner.run()
    out = {k: result.summary.get(k) for k in KEYS}
    out["wall_s"] = time.perf_counter() - start
    summary = getattr(runner.controller, "planner_summary", None)
    if summary is not None:
        out.update(summary())
        out["solve_s"] = list(runner.controller.solve_times)
        out["iterations"] = list(runner.controller.iterations)
    return out


def run_mpc_benchmark(overrides: list[str] = ()) -> dict:
    """Solve time per replan and iterations per replan over BENCH_TURNS (every replan of each run)."""
    from app.bench.machine import machine

    solves, iterations, runs = [], [], {}
    for name in BENCH_TURNS:
        path, rpy = TURNS[name]
        r = run_one(path, rpy, "mpc", list(overrides))
        solves += r["solve_s"]
        iterations += r["iterations"]
        runs[name] = {"time_to_within_1_deg_s": r["time_to_within_1_deg_s"], "replans": r["planner_solves"],
                      "solve_ms_median": r["planner_solve_ms_median"], "solve_ms_p99": r["planner_solve_ms_p99"]}
    if not solves:
        from app.config.errors import ConfigError

        raise ConfigError("--set", f"no replan in the benchmark's turns with {list(overrides)}: nothing to time")
    st, it = np.array(solves) * 1e3, np.array(iterations)
    return {"machine": machine(), "replans": len(st), "solve_ms_median": float(np.median(st)),
            "solve_ms_p99": float(np.percentile(st, 99)), "solve_ms_max": float(st.max()),
            "replan_rate_hz_at_median": float(1e3 / np.median(st)), "replan_rate_hz_at_p99":
            float(1e3 / np.percentile(st, 99)), "iterations_median": float(np.median(it)),
            "iterations_p99": float(np.percentile(it, 99)), "runs": runs}


def _time(r: dict) -> float:
    t = r.get("time_to_within_1_deg_s")
    return float("inf") if t is None or (isinstance(t, float) and np.isnan(t)) else float(t)


def _percentile(times: np.ndarray, q: float) -> float:
    """Linear between samples; with unreached attitudes (inf) among them, the sample at or above (inf when one is
    unreached: a percentile never hides one)."""
    return float(np.percentile(times, q, method="linear" if np.isfinite(times).all() else "higher"))


def summarize(rows: list[dict], d_s: float = 0.03) -> dict:
    """Per planner: median / p95 / worst time to 1 deg, the closest all-pairs distance, limit violations and
    integrated momentum; the per-attitude ratio mpc / strokes; and the issue's bounds, met or missed by how much."""
    out: dict = {}
    for name in ("mpc", "strokes"):
        runs = [r[name] for r in rows if name in r]
        if not runs:
            continue
        times = np.array([_time(r) for r in runs])
        out[name] = {"n": len(runs), "reached": int(np.isfinite(times).sum()), "median_s": _percentile(times, 50),
                     "p95_s": _percentile(times, 95), "worst_s": float(times.max()),
                     "min_all_pairs_m": float(min(r["min_capsule_distance_all_pairs_m"] for r in runs)),
                     "limit_violations": int(sum(r["joint_limit_violations"] + r["velocity_limit_violations"]
                                                 + r["acceleration_limit_violations"] for r in runs)),
                     "max_integrated_momentum": float(max(max(r["max_integrated_angular_momentum"],
                                                              r["max_integrated_linear_momentum"]) for r in runs))}
    both = [r for r in rows if "mpc" in r and "strokes" in r]
    if both:
        pairs = [(r, _time(r["mpc"]), _time(r["strokes"])) for r in both]
        compared = [(r, tm / max(ts, 1e-9)) for r, tm, ts in pairs if np.isfinite(ts)]  # inf: mpc missed it
        ratio = np.array([x for _, x in compared] or [np.nan])  # none: the strokes reached none to compare with
        worst = int(np.argmax(ratio))
        neither = sum(bool(not np.isfinite(tm) and not np.isfinite(ts)) for _, tm, ts in pairs)
        mpc_only = sum(bool(np.isfinite(tm) and not np.isfinite(ts)) for _, tm, ts in pairs)
        out["ratio"] = {"median": float(np.median(ratio)) if compared else None,
                        "worst": float(ratio[worst]) if compared else None,
                        "worst_attitude": compared[worst][0].get("name") if compared else None,
                        "slower_than_1.1": int((ratio > 1.1).sum()),
                        "reached_by_neither": neither, "reached_by_mpc_only": mpc_only}
    if "mpc" in out:
        m = out["mpc"]
        bounds = {"median_s <= 4.0": m["median_s"] - 4.0, "p95_s <= 6.0": m["p95_s"] - 6.0,
                  "worst_s <= 6.5": m["worst_s"] - 6.5,
                  "all pairs >= d_s - 1 mm": (d_s - 1e-3) - m["min_all_pairs_m"],
                  "0 limit violations": float(m["limit_violations"]),
                  "momentum <= 1e-6": m["max_integrated_momentum"] - 1e-6}
        if "ratio" in out and out["ratio"]["worst"] is not None:
            bounds["no attitude > 10 % slower"] = out["ratio"]["worst"] - 1.1
        out["bounds"] = {k: {"met": v <= 0.0, "excess": max(0.0, float(v))} for k, v in bounds.items()}
    return out


def sweep_rows(out_dir: Path) -> list[dict]:
    """An SO(3) sweep's results (`vary.planner`), one row per attitude with each planner's run."""
    from app.sweep.results import read_run, read_sweep_json

    meta = read_sweep_json(out_dir)
    by_target: dict[tuple, dict] = {}
    for vid in meta["ids"]:
        record = read_run(out_dir, vid)
        if record is None or record["status"] != "ok":
            continue
        key = tuple(round(a, 9) for a in record["target_rpy_deg"])
        row = by_target.setdefault(key, {"name": f"rpy {[round(a, 1) for a in key]}"})
        row[record["vary"].get("planner", "strokes")] = record["summary"]
    return list(by_target.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.bench.mpc")
    ap.add_argument("what", choices=("turns", "report", "rates", "reach"))
    ap.add_argument("dir", nargs="?", type=Path, help="report: the sweep's --out directory; reach: the scenario")
    ap.add_argument("--starts", type=int, default=6, help="reach: starting points of the least squares")
    ap.add_argument("--out", type=Path, help="turns: append one JSON line per turn")
    ap.add_argument("--set", action="append", default=[], help="a scenario key of every mpc run (mpc.KEY=VALUE)")
    ap.add_argument("--skip-strokes", action="store_true")
    ap.add_argument("--only", action="append", default=[], help="turns: only these (e.g. roll_180)")
    a = ap.parse_args(argv)
    if a.what == "rates":
        from app.planner.rates import main as rates_main

        return rates_main()
    if a.what == "reach":
        from app.bench.vs_reach import best_feature_error

        if a.dir is None:
            ap.error("reach needs a visual-servoing scenario")
        print(json.dumps(best_feature_error(str(a.dir), a.starts), indent=1))
        return 0
    if a.what == "report":
        if a.dir is None:
            ap.error("report needs the sweep's directory")
        print(json.dumps(summarize(sweep_rows(a.dir)), indent=1))
        return 0
    rows = []
    out = a.out.open("a") if a.out else None
    for name, (path, rpy) in TURNS.items():
        if a.only and name not in a.only:
            continue
        row = {"name": name, "rpy_deg": rpy, "mpc": run_one(path, rpy, "mpc", a.set)}
        for key in ("solve_s", "iterations"):
            row["mpc"].pop(key)
        if not a.skip_strokes:
            row["strokes"] = run_one(path, rpy, "strokes")
        rows.append(row)
        line = json.dumps(row)
        print(line, flush=True)
        if out:
            out.write(line + "\n")
            out.flush()
    print(json.dumps(summarize(rows), indent=1), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
