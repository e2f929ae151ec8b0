"""`orbit-teleop`: the command line, its parser and dispatch; each command's work lives in its package. Bad input
exits with code 2 and a message naming the problem."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.config.errors import ConfigError

EXIT_BAD_INPUT = 2


def _warn(message: str) -> None:
    print(f"orbit-teleop: warning: {message}", file=sys.stderr)


def _cmd_run(args: argparse.Namespace) -> int:
    from app.runner.command import run_command

    return run_command(args.scenario, args.set, args.out, args.record, args.compare_dynamics, args.quiet)


def _cmd_gaits(args: argparse.Namespace) -> int:
    from app.tools.gait_search import search_library

    table, path = search_library(args.robot, args.seeds, args.iterations, args.d_s, write=not args.dry_run,
                                 log=lambda m: print(m, file=sys.stderr, flush=True))
    print(table)
    if path is not None:
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from app.bench.command import bench_command

    return bench_command(args)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from app.sweep.command import cmd_sweep

    return cmd_sweep(args)


def _cmd_sweep_report(args: argparse.Namespace) -> int:
    from app.sweep.command import cmd_sweep_report

    return cmd_sweep_report(args)


def _cmd_serve(args: argparse.Namespace) -> int:
    from app.ui.serve import serve

    return serve(args.robot, args.scenario, args.host, args.port, args.speed, args.set, args.record_dir, args.token,
                 args.no_token, args.control_idle)


def _cmd_replay(args: argparse.Namespace) -> int:
    from app.record.mcap_file import RecordingError, open_recording

    rec = open_recording(args.file, "verifying" if args.verify else "replaying", _warn)
    if not args.verify:
        from app.ui.serve import serve_replay

        return serve_replay(rec, args.file, args.host, args.port, args.token, args.no_token)
    from app.verify import verify

    try:
        result = verify(rec)
    except RecordingError as e:
        raise ConfigError("FILE", f"{args.file}: cannot verify: {e}") from None
    name = rec.metadata.get("scenario_name") or rec.metadata.get("kind", "recording")
    print(f"{args.file}: {name} on {rec.metadata.get('robot')}, {len(rec.steps)} steps, "
          f"{len(rec.commands)} commands: {result.describe()}")
    return 0 if result.identical else 1


def _cmd_recover(args: argparse.Namespace) -> int:
    from app.record.recover import recover_in_place

    print(recover_in_place(args.file))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from app.record.export import export
    from app.record.mcap_file import open_recording
    from app.ui.html_export import html_window, write_html_replay

    rec = open_recording(args.file, "exporting", _warn)
    if not rec.steps:
        raise ConfigError("FILE", f"{args.file} holds no control steps to export")
    rate, start, end = html_window(args.html, args.html_rate, args.html_from, args.html_to, rec.steps[-1].t)
    out = Path(args.out)
    try:
        written = export(rec, out)
        if args.html:
            written += write_html_replay(rec, out / "replay", rate_hz=rate, start_s=start, end_s=end)
    except OSError as e:
        raise ConfigError("--out", f"cannot write {e.filename or args.out}: {e.strerror or e}") from None
    except RuntimeError as e:
        raise ConfigError("--html", str(e)) from None
    print(f"{args.file}: {len(rec.steps)} steps -> {len(written)} files in {args.out}")
    if not args.html and (out / "replay").is_dir():
        print(f"orbit-teleop: note: {out / 'replay'} is from an earlier export (--html rewrites it)", file=sys.stderr)
    if args.html:
        print(f"3D replay: open {out / 'replay' / 'replay.html'} in a browser (it plays offline)")
    return 0


def _token_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--token", default=None,
                        help="the token a browser must present off loopback (default: ORBIT_TELEOP_TOKEN, else a "
                             "random one, printed in the address); prefer the variable: a command line shows in ps")
    parser.add_argument("--no-token", action="store_true",
                        help="no token even off loopback (anyone who can reach the port can use the app)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="orbit-teleop", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario headless and write summary.json and trajectory.npz")
    run.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario key, e.g. --set duration_s=5 --set target.base_rpy_deg=[0,0,45]")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--record", metavar="FILE", help="also record the run to an MCAP file")
    run.add_argument("--compare-dynamics", action="store_true",
                     help="then replay the commanded joint motion open loop in MuJoCo and report the base "
                          "orientation gap (kinematic_dynamic_gap_deg)")
    run.set_defaults(func=_cmd_run)

    bench = sub.add_parser("bench", help="time the control step, per part and per QP back-end, against PlaCo")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--steps", type=int, default=1500, help="control steps per measurement (>= 1000)")
    bench.add_argument("--robot", default="g1")
    bench.add_argument("--rounds", type=int, default=None,
                       help="runs of each controller, in ABBA order, for orientation_ratio_vs_placo (default 4); with "
                            "--sweep, rounds of a 1-worker and a 2-worker pass (default 7); not used by --loop "
                            "and --dynamics")
    bench.add_argument("--backends", nargs="*", default=None, help="QP back-ends to time (default: all installed)")
    bench.add_argument("--loop", action="store_true",
                       help="time the server loop's period and session step instead (without and with a browser)")
    bench.add_argument("--rates", nargs="+", type=float, default=[100.0, 500.0, 1000.0], metavar="HZ",
                       help="with --loop: the loop rates, space-separated (default 100 500 1000)")
    bench.add_argument("--dynamics", action="store_true",
                       help="time the dynamic simulation and the rendered camera instead (frames/s, x real time)")
    bench.add_argument("--sweep", action="store_true",
                       help="time a 20-variant sweep on Ray with 1 and 2 workers instead (speedup, Ray's overhead)")
    bench.add_argument("--mpc", action="store_true",
                       help="time the MPC planner's solves instead (per replan over three large turns: ms, "
                            "iterations), then the planner live beside the 1 kHz loop with a browser")
    bench.add_argument("--seconds", type=float, default=None,
                       help="with --loop, --dynamics or --headless: simulated seconds per run (default 10; "
                            "20 with --headless); with --mpc: the live run's wall-clock length (default 12)")
    bench.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario key of every run, e.g. --set 'core=\"python\"' (the step benchmark "
                            "then still sets each measurement's own core, solver and controller)")
    bench.add_argument("--no-browser", action="store_true", help="with --loop or --mpc: no browser watching")
    bench.add_argument("--headless", action="store_true",
                       help="where a headless run's step time goes instead, by part (controller, simulation step, "
                            "momentum, bookkeeping, errors, the rest)")
    bench.add_argument("--python-sim", action="store_true",
                       help="with --headless: the simulation step and the bookkeeping on their Python references")
    bench.set_defaults(func=_cmd_bench)

    serve = sub.add_parser("serve", help="start the browser app: the robot, its controller and simulation")
    serve.add_argument("--robot", default="g1", help="a robot of robot_models/ (default g1)")
    serve.add_argument("--scenario", default=None, help="start from a scenario file (paused, its target set)")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    serve.add_argument("--port", type=int, default=8080)
    serve.add_argument("--speed", type=float, default=1.0, help="simulation time per wall-clock time")
    serve.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario key, e.g. --set dt=0.002 --set lambda=2")
    serve.add_argument("--record-dir", metavar="DIR",
                       help="record the whole session to DIR/session-<time>.mcap (without it, the Record button "
                            "writes to ./sessions)")
    serve.add_argument("--control-idle", type=float, default=60.0, metavar="SECONDS",
                       help="an operator idle this long loses control to a browser that asked for it (default 60)")
    _token_options(serve)
    serve.set_defaults(func=_cmd_serve)

    replay = sub.add_parser("replay", help="play a recording in the browser, or --verify it by re-running it")
    replay.add_argument("file", metavar="FILE")
    replay.add_argument("--host", default="127.0.0.1")
    replay.add_argument("--port", type=int, default=8080)
    replay.add_argument("--verify", action="store_true",
                        help="re-run the controller from the recorded commands and compare trajectories")
    _token_options(replay)
    replay.set_defaults(func=_cmd_replay)

    export = sub.add_parser("export", help="CSV time series and PNG/SVG plots of a recording")
    export.add_argument("file", metavar="FILE")
    export.add_argument("--out", required=True, help="output directory")
    export.add_argument("--html", action="store_true", help="also a 3D replay for the browser (OUT/replay)")
    export.add_argument("--html-rate", type=float, default=None, help="frames per second of the 3D replay (15)")
    export.add_argument("--html-from", type=float, default=None, help="start of the 3D replay (s, default 0)")
    export.add_argument("--html-to", type=float, default=None, help="end of the 3D replay (s; default: the end)")
    export.set_defaults(func=_cmd_export)

    rec = sub.add_parser("recover", help="rewrite a recording cut short (killed writer) with its index")
    rec.add_argument("file", metavar="FILE")
    rec.set_defaults(func=_cmd_recover)

    gaits = sub.add_parser("gaits", help="find the robot's cyclic gaits (one per body axis and direction) and write "
                                         "robot_models/ROBOT/gaits.toml with its table")
    gaits.add_argument("robot", help="a robot of robot_models/ (its robot.toml names the [gaits] joints)")
    gaits.add_argument("--seeds", type=int, default=3,
                       help="local searches per gait and period, the best is kept (default 3)")
    gaits.add_argument("--iterations", type=int, default=150, help="SLSQP iterations per search (default 150)")
    gaits.add_argument("--d-s", type=float, default=0.03,
                       help="safety distance every capsule pair keeps, m (default 0.03)")
    gaits.add_argument("--dry-run", action="store_true", help="print the table, write nothing")
    gaits.set_defaults(func=_cmd_gaits)

    sweep = sub.add_parser("sweep", help="run every variant of a sweep file (a base scenario, [set], [vary], "
                                         "[targets]) on Ray and write tables, plots and a report")
    sweep.add_argument("sweep", metavar="SWEEP.toml", help="sweep file (see sweeps/)")
    sweep.add_argument("--out", required=True, help="output directory (run again with the same one to resume)")
    sweep.add_argument("--workers", type=int, default=None,
                       help="CPUs of the local Ray instance (default: all); with --address, tasks in flight")
    sweep.add_argument("--address", default=None, help="join a running Ray cluster: auto or HOST:PORT")
    sweep.add_argument("--keep-trajectories", action="store_true", help="also write runs/<id>/trajectory.npz")
    sweep.add_argument("--dry-run", action="store_true",
                       help="validate every variant, print their number and the first ids; run nothing")
    sweep.set_defaults(func=_cmd_sweep)

    sweep_report = sub.add_parser("sweep-report", help="rebuild a sweep's results tables, plots and report.md")
    sweep_report.add_argument("dir", metavar="DIR", help="the sweep's --out directory")
    sweep_report.set_defaults(func=_cmd_sweep_report)

    sub.add_parser("capsules", help="fit capsules to a robot's meshes and propose collision pairs "
                   "(orbit-teleop capsules --help)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # multiprocessing's resource tracker (started with this interpreter's warning options) removes what a killed
    # process left in /dev/shm, and would warn that it did: the operator is told of the kill itself instead.
    if "ignore::UserWarning:multiprocessing.resource_tracker" not in sys.warnoptions:
        sys.warnoptions.append("ignore::UserWarning:multiprocessing.resource_tracker")
    if argv[:1] == ["capsules"]:  # the capsule tool has its own parser (and --help)
        from app.tools.capsule_fit import main as capsules_main

        return capsules_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as e:
        print(f"orbit-teleop: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
