"""`orbit-teleop bench`: which benchmark a command line asks for, checked before anything runs."""

from __future__ import annotations

import json

from app.config.errors import ConfigError
from app.config.fields import check_float


def rounds_option(given: int | None, default: int) -> int:
    if given is not None and given < 1:
        raise ConfigError("--rounds", f"at least 1, got {given}")
    return default if given is None else given


def mpc_line(report: dict) -> str:
    live = report["live"]
    return (f"MPC planner: {report['replans']} replans, solve {report['solve_ms_median']:.2f} ms median, "
            f"{report['solve_ms_p99']:.2f} ms p99 ({report['replan_rate_hz_at_p99']:.0f} Hz at p99), "
            f"{report['iterations_median']:.0f} iterations median; live beside the 1 kHz loop"
            f"{' with a browser' if live['browser'] else ''}: {live['replan_rate_hz']:.1f} replans/s, a changed "
            f"target's first plan after {live['switch_ms_p95']:.0f} ms p95, loop p99 "
            f"{live['loop']['p99_over_dt']:.2f} dt, {live['loop']['overruns']} overruns of "
            f"{live['loop']['window_steps']} steps")


def bench_command(args) -> int:
    """Runs the benchmark the options name (the step by default) and prints its JSON report with `--json`."""
    from app.config.robot import load_robot_config

    chosen = [name for name in ("loop", "dynamics", "sweep", "headless", "mpc") if getattr(args, name)]
    if len(chosen) > 1:
        raise ConfigError(f"--{chosen[1]}", f"one benchmark at a time: --{chosen[0]} is given too")
    if args.set and args.sweep:
        raise ConfigError("--set", "bench --sweep times its own 20 variants: --set applies to the other benchmarks")
    if args.python_sim and not args.headless:
        raise ConfigError("--python-sim", "only with --headless")
    if args.set:  # checked on the scenario every benchmark runs, before anything runs
        from app.config.paths import SCENARIOS_DIR
        from app.config.scenario import load_scenario

        load_scenario(SCENARIOS_DIR / "g1_yaw_90.toml", [*args.set, f'robot="{args.robot}"'])
    given = args.seconds
    default_seconds = 20.0 if args.headless else 10.0
    args.seconds = default_seconds if given is None else given
    if args.mpc:
        from app.bench.mpc import run_mpc_benchmark
        from app.bench.mpc_live import CHANGES, HOLD_S, run_live_benchmark

        unused = {"--robot": args.robot != "g1", "--rounds": args.rounds is not None,
                  "--set planner": any(s.split("=", 1)[0].strip() == "planner" for s in args.set)}
        for option, is_given in unused.items():
            if is_given:
                raise ConfigError(option.split()[0], f"bench --mpc times G1's large turns with planner = \"mpc\": "
                                                     f"{option} does not apply")
        changes = CHANGES if given is None else \
            round(check_float("--seconds", given, minimum=2 * HOLD_S, maximum=600.0) / HOLD_S)
        report = run_mpc_benchmark(overrides=args.set)
        report["live"] = run_live_benchmark(overrides=args.set, browser=not args.no_browser, changes=changes)
        if not args.json:
            print(mpc_line(report))
    elif args.dynamics:
        from app.bench.dynamics import run_dynamics_benchmark

        load_robot_config(args.robot)
        seconds = check_float("--seconds", args.seconds, minimum=1.0, maximum=600.0)
        report = run_dynamics_benchmark(seconds=seconds, robot=args.robot, overrides=args.set)
    elif args.sweep:
        from app.bench.sweep import ROUNDS, run_sweep_benchmark

        report = run_sweep_benchmark(rounds=rounds_option(args.rounds, ROUNDS))
    elif args.loop:
        from app.bench.loop import run_loop_benchmark

        load_robot_config(args.robot)
        seconds = check_float("--seconds", args.seconds, minimum=2.0, maximum=600.0)
        rates = [check_float("--rates", r, minimum=1.0, maximum=2000.0) for r in args.rates]
        report = run_loop_benchmark(seconds=seconds, robot=args.robot, rates=rates, browser=not args.no_browser,
                                    overrides=tuple(args.set))
    elif args.headless:
        from app.bench.headless import headless_breakdown

        load_robot_config(args.robot)
        seconds = check_float("--seconds", args.seconds, minimum=1.0, maximum=600.0)
        report = headless_breakdown(args.robot, seconds, args.set, args.python_sim)
        if not args.json:
            print(json.dumps(report, indent=2))
    else:
        from app.bench.step import RATIO_ROUNDS, run_benchmark

        report = run_benchmark(steps=args.steps, robot=args.robot, backends=args.backends,
                               rounds=rounds_option(args.rounds, RATIO_ROUNDS), overrides=args.set)
    if args.json:
        print(json.dumps(report, indent=2))
    return 0
