"""`orbit-teleop capsules ROBOT`: fit capsules to a robot's visual meshes and propose its collision pairs.

The command's parser and its sequence: meshes, fit, pairs, report, and the file only if every listed pair is
clear of `d_s` at `q_d`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from app.config.errors import ConfigError
from app.model.robot_model import RobotModel
from app.tools.capsule_fit.meshes import load_mesh_parts
from app.tools.capsule_fit.options import FIT_CONFIG, FitOptions, load_fit_config
from app.tools.capsule_fit.output import format_report, to_toml
from app.tools.capsule_fit.pairs import propose_pairs
from app.tools.capsule_fit.robot import fit_configured_capsules, fit_robot_capsules


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="orbit-teleop capsules", description=__doc__.splitlines()[0])
    ap.add_argument("robot", help="robot name (robot_models/<robot>) or directory")
    ap.add_argument("--samples", type=int, default=2000, help="random configurations for the pair search")
    ap.add_argument("--threshold", type=float, default=0.05, help="m: keep pairs that come closer than this")
    ap.add_argument("--d-s", type=float, default=0.03,
                    help="m: safety distance: capsule-tree neighbours closer than this at q_d or in every sample "
                    "are adjacent (not listed); every listed pair must be farther at q_d")
    ap.add_argument("--coverage", type=float, default=FitOptions.coverage,
                    help="fraction of surface samples each capsule must enclose (default 1: every vertex)")
    ap.add_argument("--max-outside", type=float, default=FitOptions.max_outside,
                    help="m: with --coverage < 1, how far a mesh point may stick out of its capsule")
    ap.add_argument("--config", type=Path, default=None,
                    help=f"which links get capsules (default robot_models/<robot>/{FIT_CONFIG} if it exists)")
    ap.add_argument("--all-links", action="store_true",
                    help=f"ignore {FIT_CONFIG}: a capsule for every link group that is not small")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="default robot_models/<robot>/capsules.toml")
    ap.add_argument("--dry-run", action="store_true", help="print the report, write nothing")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    if args.samples < 1 or args.threshold <= 0.0 or args.d_s < 0.0:
        print("capsules: --samples must be >= 1, --threshold > 0 and --d-s >= 0", file=sys.stderr)
        return 2
    try:
        robot = RobotModel.load(args.robot)
    except ConfigError as e:
        print(f"capsules: {e}", file=sys.stderr)
        return 2
    config_path = args.config if args.config is not None else robot.config.directory / FIT_CONFIG
    groups = None
    if not args.all_links and (args.config is not None or config_path.is_file()):
        try:
            groups = load_fit_config(config_path)
        except ConfigError as e:
            print(f"capsules: {e}", file=sys.stderr)
            return 2
    options = FitOptions(coverage=args.coverage, max_outside=args.max_outside)
    rng = np.random.default_rng(args.seed)
    timings = {}
    t0 = time.perf_counter()
    parts = load_mesh_parts(robot, options, rng)
    timings["meshes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        if groups is None:
            result = fit_robot_capsules(robot, options, rng, parts)
        else:
            result = fit_configured_capsules(robot, groups, options, rng, parts)
    except ConfigError as e:
        print(f"capsules: {e}", file=sys.stderr)
        return 2
    timings["fit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    result.pairs = propose_pairs(robot, result.capsules, args.samples, args.threshold, rng, d_s=args.d_s)
    timings["pairs"] = time.perf_counter() - t0
    result.timings = timings
    print(format_report(result, robot, args.threshold, args.d_s))
    p = result.pairs
    too_close = [k for k in p.select("kept") if p.at_q_d[k] <= args.d_s]
    if too_close:
        print(f"capsules: {len(too_close)} listed pairs are within d_s = {args.d_s} m at q_d; nothing written",
              file=sys.stderr)
        return 1
    if not args.dry_run:
        out = args.out if args.out is not None else robot.config.directory / "capsules.toml"
        settings = {"config": config_path.name if groups is not None else "none (every link group)",
                    "samples": args.samples, "seed": args.seed, "threshold_m": float(args.threshold),
                    "d_s_m": float(args.d_s), "coverage_target": float(args.coverage),
                    "max_outside_m": float(args.max_outside)}
        command = "orbit-teleop capsules " + shlex.join(argv)
        out.write_text(to_toml(result, robot.model, command, settings))
        print(f"wrote {out}")
    return 0

