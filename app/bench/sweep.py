"""`orbit-teleop bench --sweep`: how a sweep scales on Ray with 1 and 2 workers, and what Ray costs per variant.

One local instance with 2 CPUs. A warm-up variant per worker first (worker start and robot load excluded); then
`ROUNDS` rounds, each timing the same 20 variants, queued as a sweep queues them, from the first submit to the
last result, once with 1 worker (an idle actor holds the other CPU) and once with 2, the order alternating from
round to round. A virtual machine's speed drifts (the same variant ran in 0.10 and then 0.15 s): the two passes
of a round run seconds apart, and each figure is a median over the rounds (the speedup: of each round's
ratio). Ray's overhead is a 1-worker pass's wall time beyond the variants' own run time (measured inside the
tasks), over that run time.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from app.bench.machine import machine
from app.config.paths import ROOT
from app.sweep.execute import Progress, run_variants
from app.sweep.ids import code_version
from app.sweep.spec import load_sweep

VARIANTS = 20
DURATION_S = 12.0  # the shipped SO(3) sweep's
ROUNDS = 7
CPUS = 2
RELEASE_TIMEOUT_S = 60.0
WARM_UP_TRIES = 5


def bench_sweep_file(directory: Path, count: int = VARIANTS, duration_s: float = DURATION_S) -> Path:
    """`count` random attitudes of G1 (seed 2) in base_orientation mode, `duration_s` each."""
    path = directory / "bench_sweep.toml"
    base = ROOT / "sweeps" / "bases" / "g1_base_orientation.toml"
    path.write_text(f'scenario = "{base}"\n[set]\nduration_s = {duration_s}\n'
                    f'[targets]\nsampler = "so3"\ncount = {count}\nseed = 2\n')
    return path


class CpuHold:
    """An actor that only holds one CPU, so that the sweep's tasks get the others."""

    def ready(self) -> bool:
        return True


def timed(variants, out: Path, version: str, workers: int) -> dict:
    """One timed pass over `variants`, queued as `sweep` queues them for `workers` CPUs."""
    from app.sweep.command import in_flight

    done: list[dict] = []
    t0 = time.perf_counter()
    run_variants(variants, out, version, in_flight(None, None, workers), False, Progress(len(variants), quiet=True),
                 on_result=lambda record, outcome: done.append(outcome))
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "run_s": sum(o.get("run_s", 0.0) for o in done),
            "pids": {o["worker"]["pid"] for o in done if "worker" in o},  # not for a task Ray gave up on
            "max_concurrency": max_concurrency(done), "failed": sum(o["status"] != "ok" for o in done)}


def max_concurrency(outcomes: list[dict]) -> int:
    """The most variants that ran at the same moment (from their start and end times inside the tasks)."""
    events = sorted([(o["started_at"], 1) for o in outcomes if "started_at" in o]
                    + [(o["started_at"] + o["run_s"], -1) for o in outcomes if "started_at" in o],
                    key=lambda e: (e[0], e[1]))
    running = peak = 0
    for _, step in events:
        running += step
        peak = max(peak, running)
    return peak


def one_worker_pass(variants, out: Path, version: str) -> dict:
    import ray

    hold = ray.remote(num_cpus=1)(CpuHold).remote()
    try:
        ray.get(hold.ready.remote(), timeout=RELEASE_TIMEOUT_S)
        result = timed(variants, out, version, 1)
    finally:
        ray.kill(hold)
    deadline = time.monotonic() + RELEASE_TIMEOUT_S
    while ray.available_resources().get("CPU", 0.0) < CPUS:
        if time.monotonic() > deadline:
            raise RuntimeError(f"the held CPU was not released within {RELEASE_TIMEOUT_S:g} s")
        time.sleep(0.05)
    return result


def summary_text(r: dict) -> str:
    rounds = ", ".join(f"{x:.2f}" for x in r["sweep_speedup_2_workers_rounds"])
    return "\n".join([
        f"sweep_speedup_2_workers {r['sweep_speedup_2_workers']:.2f} (median of the rounds: {rounds})",
        f"ray_overhead_fraction {r['ray_overhead_fraction']:.3f} "
        f"({r['ray_overhead_per_variant_ms']:.1f} ms per variant)",
        f"wall time of {r['variants']} variants: {r['wall_1_worker_s']:.2f} s with 1 worker, "
        f"{r['wall_2_workers_s']:.2f} s with 2; one variant ({r['duration_s']:g} s simulated): "
        f"{r['variant_run_s_mean_1_worker']:.3f} s with 1 worker, {r['variant_run_s_mean_2_workers']:.3f} s with 2",
        f"machine: {r['machine']['cpu']}, {r['machine']['cores']} cores",
    ])


def run_sweep_benchmark(rounds: int = ROUNDS, count: int = VARIANTS, duration_s: float = DURATION_S,
                        log=None) -> dict:
    import ray

    from app.sweep.command import start_ray

    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))

    with tempfile.TemporaryDirectory(prefix="orbit-bench-sweep-") as tmp:
        tmp = Path(tmp)
        variants = list(load_sweep(bench_sweep_file(tmp, count, duration_s)).variants)
        version = code_version()
        # The holding actor is one worker more than the CPUs: Ray would kill the idle warm worker a second into
        # a 1-worker pass, and the next 2-worker pass would time a cold start (raising the soft limit instead
        # makes Ray start a spare worker during every 2-worker pass).
        local = start_ray(None, CPUS, env={"RAY_idle_worker_killing_time_threshold_ms": str(3_600_000)})
        try:
            log(f"warm-up: one variant per worker on a local Ray instance with {CPUS} CPUs ...")
            warmed: set[int] = set()
            for attempt in range(WARM_UP_TRIES):  # a worker that starts late leaves its variant to the other one
                warmed |= timed(variants[:CPUS], tmp / f"warmup{attempt}", version, CPUS)["pids"]
                if len(warmed) >= CPUS:
                    break
            else:
                raise RuntimeError(f"the warm-up ran on {len(warmed)} workers, not {CPUS}, in {WARM_UP_TRIES} tries")
            one: list[dict] = []
            two: list[dict] = []
            for r in range(rounds):
                log(f"round {r + 1}/{rounds}: {count} variants with 1 and with 2 workers ...")
                for workers in ((1, 2) if r % 2 == 0 else (2, 1)):
                    out = tmp / f"round{r}-w{workers}"
                    if workers == 1:
                        one.append(one_worker_pass(variants, out, version))
                    else:
                        two.append(timed(variants, out, version, 2))
        finally:
            try:
                ray.shutdown()
            finally:
                local.stop()
    wall_1 = [p["wall_s"] for p in one]
    wall_2 = [p["wall_s"] for p in two]
    run_1 = [p["run_s"] for p in one]
    speedups = [a / b for a, b in zip(wall_1, wall_2, strict=True)]
    overhead = [(w - r) / r for w, r in zip(wall_1, run_1, strict=True)]
    report = {
        "machine": machine(),
        "variants": count,
        "duration_s": duration_s,
        "rounds": rounds,
        "wall_1_worker_s": statistics.median(wall_1),
        "wall_2_workers_s": statistics.median(wall_2),
        "wall_1_worker_s_rounds": wall_1,
        "wall_2_workers_s_rounds": wall_2,
        # a pass's mean run time per variant, the median over the rounds
        "variant_run_s_mean_1_worker": statistics.median(run_1) / count,
        "variant_run_s_mean_2_workers": statistics.median(p["run_s"] for p in two) / count,
        "sweep_speedup_2_workers": statistics.median(speedups),
        "sweep_speedup_2_workers_rounds": speedups,
        "ray_overhead_fraction": statistics.median(overhead),
        "ray_overhead_fraction_rounds": overhead,
        "ray_overhead_per_variant_ms": 1e3 * statistics.median(w - r for w, r in zip(wall_1, run_1, strict=True))
        / count,
        "max_concurrency_1_worker": max(p["max_concurrency"] for p in one),
        "max_concurrency_2_workers": max(p["max_concurrency"] for p in two),
        "failed": sum(p["failed"] for p in one + two),
        "workers_started_after_warm_up": len(set().union(*(p["pids"] for p in one + two)) - warmed),
        "load_average_1min": os.getloadavg()[0],
    }
    log(summary_text(report))
    return report
