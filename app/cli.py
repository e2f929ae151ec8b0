"""`orbit-teleop`: the command line. Bad input exits with code 2 and a message naming the problem."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.config.errors import ConfigError

EXIT_BAD_INPUT = 2


def _cmd_run(args: argparse.Namespace) -> int:
    from app.config.scenario import load_scenario
    from app.runner.run import ScenarioRunner, write_outputs

    scenario = load_scenario(args.scenario, args.set)
    if args.compare_dynamics and scenario.sim != "kinematic":
        raise ConfigError("--compare-dynamics", 'runs the scenario kinematically first: it needs sim = "kinematic"')
    runner = ScenarioRunner(scenario)
    writer = None
    if args.record:
        from app.record.mcap_file import SessionWriter
        from app.record.metadata import session_metadata

        meta = session_metadata("scenario", runner.robot.config, scenario.data, scenario.settings,
                                scenario_name=scenario.name)
        try:
            writer = SessionWriter(args.record, meta)
        except OSError as e:
            raise ConfigError("--record", f"cannot write {args.record}: {e.strerror or e}") from None
    width = 30

    terminal = sys.stderr.isatty()

    def progress(k: int, n: int) -> None:
        """A bar redrawn every 1 % on a terminal; in a log (CI, a pipe), one line every 10 %."""
        if args.quiet or (k % max(1, n // (100 if terminal else 10)) and k != n):
            return
        done = int(width * k / n)
        line = f"  {scenario.name} [{'#' * done}{'.' * (width - done)}] {100 * k // n:3d}%"
        if terminal:
            print(f"\r{line}", end="\n" if k == n else "", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    try:
        result = runner.run(progress, observer=writer.step if writer else None)
    finally:
        if writer is not None:
            writer.close()
    if args.compare_dynamics:
        from app.runner.compare import compare_dynamics

        result.summary.update(compare_dynamics(runner.robot, result.q, result.v, scenario.dt, scenario.physics_dt,
                                                     scenario.core))
    try:
        write_outputs(result, Path(args.out))
    except OSError as e:
        raise ConfigError("--out", f"cannot write {args.out}: {e.strerror or e}") from None
    s = result.summary
    if "final_orientation_error_deg" in s:
        err = f"orientation error {s['final_orientation_error_deg']:.3f} deg"
    else:
        err = f"feature error {s['final_feature_error']:.2e} (from {s['initial_feature_error']:.2e})"
    print(
        f"{scenario.name}: {err} after {s['duration_s']:g} s | min distance {s['min_capsule_distance_m'] * 1e3:.1f} mm"
        f" (d_s {s['safety_margin_m'] * 1e3:.0f}) | |Av| max {s['max_momentum_residual']:.1e} | qp failures "
        f"{s['qp_failures']} | relaxations {s['constraint_relaxations']} | step {s['step_time_ms_median']:.3f} ms"
        f" median -> {args.out}"
    )
    if "kinematic_dynamic_gap_deg" in s:
        print(f"  dynamics: kinematic/dynamic base gap {s['kinematic_dynamic_gap_deg']:.1e} deg at the end | momentum"
              f" drift {s['dynamic_linear_momentum_drift']:.1e} kg m/s, {s['dynamic_angular_momentum_drift']:.1e}"
              f" kg m^2/s")
    if s.get("features_lost"):
        print(f"  camera: {'; '.join(s['features_lost'])} ({s['features_lost_steps']} steps held)")
    return 0


def _cmd_gaits(args: argparse.Namespace) -> int:
    from app.gaits.library import library_path, markdown_table, table_rows, write_library
    from app.gaits.optimize import GaitSearch, optimize_gait
    from app.model.robot_model import RobotModel

    robot = RobotModel.load(args.robot)
    joints = robot.config.gait_joints
    if not joints:
        raise ConfigError("gaits.joints", f"{args.robot}'s robot.toml names no joints for its gaits")
    for j in joints:
        if j not in robot.joint_names:
            raise ConfigError("gaits.joints", f"no joint named {j!r} in {args.robot}")
    from app.config.fields import check_float

    seeds = int(check_float("--seeds", args.seeds, minimum=1, maximum=100))
    iterations = int(check_float("--iterations", args.iterations, minimum=1, maximum=10_000))
    d_s = check_float("--d-s", args.d_s, minimum=0.0, maximum=0.5)
    search = GaitSearch(joints=joints, seeds=seeds, max_iterations=iterations, d_s=d_s)
    gaits = []
    for axis in range(3):
        for direction in (1, -1):
            try:
                gaits.append(optimize_gait(robot, axis, direction, search, periods=robot.config.gait_periods,
                                           log=lambda m: print(m, file=sys.stderr, flush=True)))
            except RuntimeError as e:
                raise ConfigError("gaits", f"{e}: try more --seeds or --iterations, a smaller --d-s, or other "
                                           f"[gaits] joints") from None
    print(markdown_table(table_rows(gaits, robot)))
    if not args.dry_run:
        path = library_path(robot)
        write_library(path, robot, gaits, f"orbit-teleop gaits {args.robot} --seeds {args.seeds} --iterations "
                                          f"{args.iterations} --d-s {args.d_s}")
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.set and args.sweep:
        raise ConfigError("--set", "bench --sweep times its own 20 variants: --set applies to the other benchmarks")
    if args.set:  # checked on the scenario every benchmark runs, before anything runs
        from app.config.robot import ROBOT_MODELS_DIR
        from app.config.scenario import load_scenario

        load_scenario(ROBOT_MODELS_DIR.parent / "scenarios" / "g1_yaw_90.toml", [*args.set, f'robot="{args.robot}"'])
    if args.dynamics:
        from app.bench_dynamics import run_dynamics_benchmark
        from app.config.fields import check_float
        from app.config.robot import load_robot_config

        load_robot_config(args.robot)
        seconds = check_float("--seconds", args.seconds, minimum=1.0, maximum=600.0)
        report = run_dynamics_benchmark(seconds=seconds, robot=args.robot, overrides=args.set)
        if args.json:
            print(json.dumps(report, indent=2))
        return 0
    if args.sweep:
        from app.sweep.bench import ROUNDS, run_sweep_benchmark

        report = run_sweep_benchmark(rounds=_rounds(args.rounds, ROUNDS))
        if args.json:
            print(json.dumps(report, indent=2))
        return 0
    if args.loop:
        from app.bench_loop import run_loop_benchmark
        from app.config.fields import check_float
        from app.config.robot import load_robot_config

        load_robot_config(args.robot)
        seconds = check_float("--seconds", args.seconds, minimum=2.0, maximum=600.0)
        rates = [check_float("--rates", r, minimum=1.0, maximum=2000.0) for r in args.rates]
        report = run_loop_benchmark(seconds=seconds, robot=args.robot, rates=rates, browser=not args.no_browser,
                                    overrides=tuple(args.set))
        if args.json:
            print(json.dumps(report, indent=2))
        return 0
    from app.bench import RATIO_ROUNDS, run_benchmark

    report = run_benchmark(steps=args.steps, robot=args.robot, backends=args.backends,
                           rounds=_rounds(args.rounds, RATIO_ROUNDS),
                           overrides=args.set)
    if args.json:
        print(json.dumps(report, indent=2))
    return 0


def _rounds(given: int | None, default: int) -> int:
    if given is not None and given < 1:
        raise ConfigError("--rounds", f"at least 1, got {given}")
    return default if given is None else given


def _cmd_sweep(args: argparse.Namespace) -> int:
    from app.sweep.command import cmd_sweep

    return cmd_sweep(args)


def _cmd_sweep_report(args: argparse.Namespace) -> int:
    from app.sweep.command import cmd_sweep_report

    return cmd_sweep_report(args)


LOOPBACK = ("127.0.0.1", "localhost", "::1")


def _check_port_free(host: str, port: int) -> None:
    """viser would silently move to the next free port: a bookmarked address must not reach another server.
    SO_REUSEADDR, as the server itself binds: connections of a server just stopped, lingering in TIME_WAIT for a
    minute, do not make the port busy (restarting the app right away failed without it); a listener does."""
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            raise ConfigError("--port", f"cannot listen on {host}:{port}: {e.strerror or e}") from None


def _stop_on_sigterm() -> None:
    """`kill`, systemd and docker stop send SIGTERM: shut down as on Ctrl-C, so the loop and recorder stop and the
    recording is closed."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _cmd_serve(args: argparse.Namespace) -> int:
    from app.server.loop import LoopSpec, check_speed
    from app.ui.app import TeleopApp

    check_speed(args.speed)
    if not 0 < args.port < 65536:
        raise ConfigError("--port", f"must be in 1..65535, got {args.port}")
    record_dir = Path(args.record_dir or "sessions")
    try:
        record_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError("--record-dir", f"cannot create {record_dir}: {e.strerror or e}") from None
    record_path = None
    if args.record_dir:
        from app.record.recorder import recording_name

        record_path = str(record_dir / recording_name(""))
        print(f"orbit-teleop: recording to {record_path}", file=sys.stderr)
    spec = LoopSpec(robot=args.robot, scenario=args.scenario, overrides=tuple(args.set), speed=args.speed,
                    record_dir=str(record_dir), record_path=record_path)
    if args.host not in LOOPBACK:
        print(f"orbit-teleop: warning: serving on {args.host}: anyone who can reach this address on the network "
              "can drive the robot", file=sys.stderr)
    print(f"orbit-teleop: starting {args.robot} ...", file=sys.stderr, flush=True)
    return _serve_until_stopped(lambda: TeleopApp(spec, host=args.host, port=args.port), args.host, args.port,
                                "(paused at q_d: take control, set a target, press Start; Ctrl-C quits)")


def _serve_until_stopped(make_app, host: str, port: int, hint: str) -> int:
    """Starts a browser app on a port known to be free, prints its address, and closes it on Ctrl-C or SIGTERM."""
    _check_port_free(host, port)
    _stop_on_sigterm()
    try:
        app = make_app()
    except OSError as e:
        raise ConfigError("--port", f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    print(f"orbit-teleop: open {app.url} {hint}", flush=True)
    try:
        app.wait_closed()
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
    return 0


def _read_recording(path: str, doing: str):
    """A recording for a command; a file that is not one is a ConfigError, an incomplete one a warning."""
    from app.record.mcap_file import RecordingError, read_recording

    try:
        rec = read_recording(path)
    except RecordingError as e:
        raise ConfigError("FILE", str(e)) from None
    if not rec.complete:
        print(f"orbit-teleop: warning: {path}: {rec.problem}; {doing} what is readable", file=sys.stderr)
    return rec


def _recording_name(rec) -> str:
    return rec.metadata.get("scenario_name") or rec.metadata.get("kind", "recording")


def _cmd_replay(args: argparse.Namespace) -> int:
    from app.record.mcap_file import RecordingError
    from app.record.verify import verify

    rec = _read_recording(args.file, "verifying" if args.verify else "replaying")
    if not args.verify:
        return _replay_in_browser(rec, args)
    try:
        result = verify(rec)
    except RecordingError as e:
        raise ConfigError("FILE", f"{args.file}: cannot verify: {e}") from None
    print(f"{args.file}: {_recording_name(rec)} on {rec.metadata.get('robot')}, {len(rec.steps)} steps, "
          f"{len(rec.commands)} commands: {result.describe()}")
    return 0 if result.identical else 1


def _replay_in_browser(rec, args: argparse.Namespace) -> int:
    from app.ui.replay import ReplayApp

    if not rec.steps:
        raise ConfigError("FILE", f"{args.file} holds no control steps to replay")
    if args.host not in LOOPBACK:
        print(f"orbit-teleop: warning: serving the replay on {args.host}", file=sys.stderr)
    return _serve_until_stopped(lambda: ReplayApp(rec, host=args.host, port=args.port), args.host, args.port,
                                f"to replay {args.file} (Ctrl-C quits)")


def _cmd_recover(args: argparse.Namespace) -> int:
    """Rewrites a damaged file in place with its index; the damaged original is kept beside it (the reader may
    not see everything a specialised tool could still get out of it)."""
    import os
    import shutil
    import tempfile

    from app.record.mcap_file import RecordingError, read_recording, rewrite

    path = Path(args.file)
    try:
        rec = read_recording(path)
    except RecordingError as e:
        raise ConfigError("FILE", str(e)) from None
    if rec.complete:
        print(f"{path}: {len(rec.steps)} steps, {len(rec.commands)} commands: complete, with its index; left as it is")
        return 0
    if not rec.steps and not rec.commands:
        raise ConfigError("FILE", f"{path}: nothing readable to recover ({rec.problem}); the file is left as it is")
    backup = path.with_name(f"{path.stem}.damaged{path.suffix}")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".mcap", dir=path.parent)
    os.close(fd)
    try:
        rewrite(rec, tmp)
        shutil.copymode(path, tmp)
        shutil.copy2(path, backup)
        os.replace(tmp, path)
    except OSError as e:
        raise ConfigError("FILE", f"cannot rewrite {path}: {e.strerror or e}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    print(f"{path}: {len(rec.steps)} steps, {len(rec.commands)} commands recovered ({rec.problem}); rewritten with "
          f"its index, the damaged original kept as {backup}")
    return 0


def _html_window(args: argparse.Namespace, end_s: float) -> tuple[float, float, float]:
    """The 3D replay's rate and time range, checked before anything is written; each error names its option."""
    from app.config.fields import check_float

    given = [name for name, value in (("--html-rate", args.html_rate), ("--html-from", args.html_from),
                                      ("--html-to", args.html_to)) if value is not None]
    if given and not args.html:
        raise ConfigError(given[0], "only with --html (the 3D replay)")
    rate = check_float("--html-rate", 15.0 if args.html_rate is None else args.html_rate, positive=True,
                       maximum=100.0)
    start = check_float("--html-from", 0.0 if args.html_from is None else args.html_from, minimum=0.0)
    if start >= end_s:
        raise ConfigError("--html-from", f"{start:g} s is not before the end of the recording ({end_s:g} s)")
    end = end_s if args.html_to is None else check_float("--html-to", args.html_to)
    if end <= start:
        raise ConfigError("--html-to", f"{end:g} s must be after --html-from ({start:g} s)")
    return rate, start, min(end, end_s)


def _cmd_export(args: argparse.Namespace) -> int:
    from app.record.export import export

    rec = _read_recording(args.file, "exporting")
    if not rec.steps:
        raise ConfigError("FILE", f"{args.file} holds no control steps to export")
    rate, start, end = _html_window(args, rec.steps[-1].t)
    try:
        written = export(rec, Path(args.out))
        if args.html:
            from app.ui.html_export import write_html_replay

            written += write_html_replay(rec, Path(args.out) / "replay", rate_hz=rate, start_s=start, end_s=end)
    except OSError as e:
        raise ConfigError("--out", f"cannot write {args.out}: {e.strerror or e}") from None
    except RuntimeError as e:
        raise ConfigError("--html", str(e)) from None
    print(f"{args.file}: {len(rec.steps)} steps -> {len(written)} files in {args.out}")
    if not args.html and (Path(args.out) / "replay").is_dir():
        print(f"orbit-teleop: note: {Path(args.out) / 'replay'} is from an earlier export (--html rewrites it)",
              file=sys.stderr)
    if args.html:
        print(f"3D replay: open {Path(args.out) / 'replay' / 'replay.html'} in a browser (it plays offline)")
    return 0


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
    bench.add_argument("--seconds", type=float, default=10.0,
                       help="with --loop or --dynamics: simulated seconds per run")
    bench.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario key of every run, e.g. --set 'core=\"python\"' (the step benchmark "
                            "then still sets each measurement's own core, solver and controller)")
    bench.add_argument("--no-browser", action="store_true", help="with --loop: skip the runs with a browser")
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
    serve.set_defaults(func=_cmd_serve)

    replay = sub.add_parser("replay", help="play a recording in the browser, or --verify it by re-running it")
    replay.add_argument("file", metavar="FILE")
    replay.add_argument("--host", default="127.0.0.1")
    replay.add_argument("--port", type=int, default=8080)
    replay.add_argument("--verify", action="store_true",
                        help="re-run the controller from the recorded commands and compare trajectories")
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
