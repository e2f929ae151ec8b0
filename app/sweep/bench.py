"""`orbit-teleop bench --sweep`: how a sweep scales on Ray with 1 and 2 workers, and what Ray costs per variant.

One local instance with 2 CPUs; a warm-up task per worker first (worker start and robot load excluded), then
the same 20 variants with 1 task in flight and with 2, each timed from the first submit to the last result.
Ray's overhead is the serial run's wall time beyond the variants' own run time (measured inside the tasks),
over that run time.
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


def run_sweep_benchmark() -> dict:
    import ray

    from app.sweep.command import start_ray

    with tempfile.TemporaryDirectory(prefix="orbit-bench-sweep-") as tmp:
        tmp = Path(tmp)
        sweep = load_sweep(bench_sweep_file(tmp))
        variants = list(sweep.variants)
        version = code_version()
        local = start_ray(None, 2)
        try:
            run_variants(variants[:2], tmp / "warmup", version, 2, False, Progress(2, quiet=True))
            timings = {}
            for workers in (1, 2):
                run_s: list[float] = []
                t0 = time.perf_counter()
                run_variants(variants, tmp / f"w{workers}", version, workers, False,
                             Progress(len(variants), quiet=True),
                             on_result=lambda record, outcome, acc=run_s: acc.append(outcome.get("run_s", 0.0)))
                timings[workers] = (time.perf_counter() - t0, sum(run_s))
        finally:
            ray.shutdown()
            local.stop()
    (wall1, work1), (wall2, work2) = timings[1], timings[2]
    return {
        "variants": VARIANTS,
        "duration_s": DURATION_S,
        "wall_1_worker_s": wall1,
        "wall_2_workers_s": wall2,
        "variant_run_s_mean_1_worker": work1 / VARIANTS,
        "variant_run_s_mean_2_workers": work2 / VARIANTS,
        "sweep_speedup_2_workers": wall1 / wall2,
        "ray_overhead_fraction": (wall1 - work1) / work1,
        "ray_overhead_per_variant_ms": 1e3 * (wall1 - work1) / VARIANTS,
        "load_average_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }
