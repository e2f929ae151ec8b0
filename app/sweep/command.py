"""`orbit-teleop sweep` and `orbit-teleop sweep-report`: validate, run what is not done yet, rebuild the tables,
plots and report."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from app.config.errors import ConfigError
from app.sweep.execute import Progress, run_variants
from app.sweep.ids import code_version
from app.sweep.results import (
    clean_staging,
    collect_rows,
    is_done,
    read_run,
    read_sweep_json,
    write_sweep_json,
    write_tables,
)
from app.sweep.spec import check_setups, load_sweep

EXIT_INTERRUPTED = 130
QUEUE_PER_CPU = 2
DRY_RUN_IDS = 10


def finish(out: Path) -> tuple[list[dict], dict]:
    """Tables rebuilt from runs/, then the plots and report.md."""
    from app.sweep.report import statistics, write_plots, write_report

    meta = read_sweep_json(out)
    rows = collect_rows(out, meta["ids"], tuple(meta["vary_keys"]))
    write_tables(out, rows)
    write_plots(out, rows, meta["vary_keys"])
    write_report(out, rows)
    return rows, statistics(rows)


def start_ray(address: str | None, workers: int | None, env: dict[str, str] | None = None):
    """A local instance with `workers` CPUs and `env` (returned, to be stopped), or the cluster at `address`
    (None)."""
    import ray

    from app.sweep.cluster import LocalRay, connect

    if address is None:
        local = LocalRay.start(workers or os.cpu_count() or 1, env)
        try:
            connect(local.address)
        except BaseException:
            local.stop()
            raise
        return local
    connect(address)
    if not ray.cluster_resources().get("CPU"):
        ray.shutdown()
        raise ConfigError("--address", f"the cluster at {address} has no CPUs")
    return None


def in_flight(address: str | None, workers: int | None, cpus: int) -> int:
    """Tasks in flight: `--workers` with `--address` (the issue's cap); else two per CPU, so that each worker
    has its next variant queued at Ray and never waits for the driver's round trip."""
    if address is not None and workers:
        return workers
    return QUEUE_PER_CPU * cpus


def cmd_sweep(args) -> int:
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", f"at least 1, got {args.workers}")
    if args.address is not None:
        from app.sweep.cluster import parse_address

        parse_address(args.address)
    sweep = load_sweep(args.sweep)
    check_setups(sweep)
    if args.dry_run:
        print(f"{sweep.path}: {len(sweep.variants)} variants")
        for v in sweep.variants[:DRY_RUN_IDS]:
            print(f"  {v.id}  {' '.join(v.overrides)}")
        return 0
    try:
        return _sweep(sweep, args)
    except KeyboardInterrupt:  # outside the run (while tables or plots are written): the next run rebuilds them
        print("orbit-teleop: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _sweep(sweep, args) -> int:
    from app.record.metadata import git_revision

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        clean_staging(out)
        version = code_version()
        write_sweep_json(out, sweep, version, git_revision())
    except OSError as e:
        raise ConfigError("--out", f"cannot write {out}: {e.strerror or e}") from None
    todo = [v for v in sweep.variants if not is_done(read_run(out, v.id), version)]
    skipped = len(sweep.variants) - len(todo)
    print(f"orbit-teleop: {len(sweep.variants)} variants, {skipped} already done, {len(todo)} to run -> {out}",
          file=sys.stderr, flush=True)
    interrupted = False
    try:
        if todo:
            interrupted = _run_on_ray(sweep, out, args)
        _, stats = finish(out)
    except OSError as e:  # a full disk: the runs written so far stay, and the next run goes on from them
        raise ConfigError("--out", f"cannot write {e.filename or out}: {e.strerror or e}; the variants written "
                                   "so far are kept (run again to go on)") from None
    frac = stats["reached_fraction"]
    print(f"{sweep.path.name}: {stats['ok']} ok, {stats['failed']} failed of {len(sweep.variants)}"
          + ("" if frac is None else f" | reached {100 * frac:.1f} %")
          + ("" if stats["median_time_s"] is None else f" | median {stats['median_time_s']:.2f} s, p95 "
                                                         f"{stats['p95_time_s']:.2f} s")
          + f" -> {out / 'report.md'}")
    if interrupted:
        print("orbit-teleop: interrupted; the finished variants are kept (run again to go on)", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _run_on_ray(sweep, out: Path, args) -> bool:
    """Runs the variants not done yet; True when interrupted (Ctrl-C). Only a Ray instance started here is shut
    down. The driver's version is taken again next to the nodes' (the sources may have changed while Ray
    started)."""
    import ray

    from app.record.metadata import git_revision
    from app.sweep.cluster import check_versions, node_versions

    local = None
    try:
        local = start_ray(args.address, args.workers)
        version = code_version()
        check_versions(node_versions(), version, "--address" if args.address else "sweep")
        write_sweep_json(out, sweep, version, git_revision())
        todo = [v for v in sweep.variants if not is_done(read_run(out, v.id), version)]
        cap = in_flight(args.address, args.workers, int(ray.cluster_resources().get("CPU", 1)))
        run_variants(todo, out, version, cap, args.keep_trajectories, Progress(len(todo)))
    except KeyboardInterrupt:
        return True
    finally:
        if ray.is_initialized():
            ray.shutdown()
        if local is not None:
            local.stop()
    return False


def cmd_sweep_report(args) -> int:
    out = Path(args.dir)
    if not (out / "sweep.json").is_file():
        raise ConfigError("DIR", f"{out} holds no sweep.json (not a sweep's --out directory)")
    rows, stats = finish(out)
    print(f"{out}: {len(rows)} variants ({stats['ok']} ok, {stats['failed']} failed) -> {out / 'report.md'}")
    return 0
