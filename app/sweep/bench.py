"""`orbit-teleop bench --sweep`: how a sweep scales on Ray with 1 and 2 workers, and what Ray costs per variant.

A local instance with 1 CPU, then one with 2; on each, a warm-up variant per worker first (worker start and
robot load excluded), then the same 20 variants, queued as a sweep queues them, timed from the first submit to
the last result. Ray's overhead is the 1-worker run's wall time beyond the variants' own run time (measured
inside the tasks), over that run time.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from app.sweep.execute import Progress, run_variants
from app.sweep.ids import code_version
from app.sweep.spec import load_sweep

VARIANTS = 20
DURATION_S = 12.0  # the shipped SO(3) sweep's
ROOT = Path(__file__).resolve().parents[2]


def bench_sweep_file(directory: Path) -> Path:
    """20 random attitudes of G1 (seed 2) in base_orientation mode, `DURATION_S` each."""
    path = directory / "bench_sweep.toml"
    base = ROOT / "sweeps" / "bases" / "g1_base_orientation.toml"
    path.write_text(f'scenario = "{base}"\n[set]\nduration_s = {DURATION_S}\n'
                    f'[targets]\nsampler = "so3"\ncount = {VARIANTS}\nseed = 2\n')
    return path


def timed_run(variants, out: Path, version: str, workers: int) -> dict:
    """Warm-up and timed run on a fresh local instance with `workers` CPUs."""
    import ray

    from app.sweep.command import in_flight, start_ray

    local = start_ray(None, workers)
    try:
        warm: list[dict] = []
        run_variants(variants[:workers], out / "warmup", version, workers, False, Progress(workers, quiet=True),
                     on_result=lambda record, outcome: warm.append(outcome))
        done: list[dict] = []
        t0 = time.perf_counter()
        run_variants(variants, out / "timed", version, in_flight(None, None, workers), False,
                     Progress(len(variants), quiet=True), on_result=lambda record, outcome: done.append(outcome))
        wall = time.perf_counter() - t0
    finally:
        ray.shutdown()
        local.stop()
    warmed = {o["worker"]["pid"] for o in warm}
    return {"wall_s": wall, "run_s": sum(o.get("run_s", 0.0) for o in done),
            "cold_workers": len({o["worker"]["pid"] for o in done} - warmed)}


def run_sweep_benchmark() -> dict:
    with tempfile.TemporaryDirectory(prefix="orbit-bench-sweep-") as tmp:
        tmp = Path(tmp)
        variants = list(load_sweep(bench_sweep_file(tmp)).variants)
        version = code_version()
        one = timed_run(variants, tmp / "w1", version, 1)
        two = timed_run(variants, tmp / "w2", version, 2)
    return {
        "variants": VARIANTS,
        "duration_s": DURATION_S,
        "wall_1_worker_s": one["wall_s"],
        "wall_2_workers_s": two["wall_s"],
        "variant_run_s_mean_1_worker": one["run_s"] / VARIANTS,
        "variant_run_s_mean_2_workers": two["run_s"] / VARIANTS,
        "sweep_speedup_2_workers": one["wall_s"] / two["wall_s"],
        "ray_overhead_fraction": (one["wall_s"] - one["run_s"]) / one["run_s"],
        "ray_overhead_per_variant_ms": 1e3 * (one["wall_s"] - one["run_s"]) / VARIANTS,
        "workers_started_after_warm_up": one["cold_workers"] + two["cold_workers"],
        "load_average_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }
