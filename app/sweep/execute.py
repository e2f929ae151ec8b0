"""Running the variants on Ray: submit up to a cap in flight, gather results as they complete, write each one.

Tasks are retried by Ray when their worker or node dies (`RETRIES`); a variant whose run raises comes back as
`failed` with its error, and the sweep goes on.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from app.sweep.results import make_record, write_run
from app.sweep.spec import Variant
from app.sweep.task import WorkerRobots, run_variant

RETRIES = 5  # per task, for a dead worker or node (not for a variant that raises)
POLL_S = 0.5


@dataclass
class Progress:
    """done / failed / ETA, redrawn in place on a terminal, one line per 10 % in a log."""

    total: int
    skipped: int = 0
    done: int = 0
    failed: int = 0
    started: float = field(default_factory=time.monotonic)
    quiet: bool = False
    _last_decile: int = -1

    def line(self) -> str:
        n = self.done + self.failed
        width = 30
        filled = int(width * n / max(1, self.total))
        elapsed = time.monotonic() - self.started
        eta = "--:--" if n == 0 else _clock(elapsed / n * (self.total - n))
        return (f"  sweep [{'#' * filled}{'.' * (width - filled)}] {n}/{self.total} | ok {self.done} | failed "
                f"{self.failed} | elapsed {_clock(elapsed)} | ETA {eta}")

    def show(self, final: bool = False) -> None:
        if self.quiet:
            return
        if sys.stderr.isatty():
            print(f"\r{self.line()}", end="\n" if final else "", file=sys.stderr, flush=True)
            return
        decile = 10 * (self.done + self.failed) // max(1, self.total)
        if decile != self._last_decile:
            self._last_decile = decile
            print(self.line(), file=sys.stderr, flush=True)


def _clock(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


def make_remote(keep_trajectories: bool):
    """The task: one CPU, the robot loaded once per worker process (the `WorkerRobots` is created once where
    Ray loads the function, in each worker)."""
    import ray

    robots = WorkerRobots()

    def sweep_variant(scenario):
        return run_variant(robots, scenario, keep_trajectories)

    return ray.remote(num_cpus=1, max_retries=RETRIES)(sweep_variant)


def run_variants(variants: list[Variant], out: Path, version: str, max_in_flight: int, keep_trajectories: bool,
                 progress: Progress, on_result: Callable[[dict, dict], None] | None = None) -> None:
    """Runs `variants`, writes each record as it completes; Ctrl-C stops the loop (KeyboardInterrupt after it)."""
    import ray

    remote = make_remote(keep_trajectories)
    queue = list(reversed(variants))
    pending: dict = {}
    with interrupt_flag() as interrupted:
        while (queue or pending) and not interrupted.is_set():
            while queue and len(pending) < max_in_flight:
                v = queue.pop()
                pending[remote.remote(v.scenario)] = v
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
            for ref in ready:
                v = pending.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as e:  # retries used up: a system failure, run again next time
                    outcome = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
                record = make_record(v, version, outcome)
                write_run(out, record, outcome.get("trajectory"))
                if record["status"] == "ok":
                    progress.done += 1
                else:
                    progress.failed += 1
                if on_result is not None:
                    on_result(record, outcome)
            progress.show()
    if interrupted.is_set():
        progress.show(final=True)
        raise KeyboardInterrupt
    progress.show(final=True)


@contextlib.contextmanager
def interrupt_flag():
    """Ctrl-C sets a flag that the gather loop reads between two waits, instead of raising inside Ray's calls
    (a KeyboardInterrupt there, or a `ray.cancel` racing a task's completion, aborts Ray 2.61's driver on a
    RAY_CHECK). The tasks in flight end with the driver's job (`ray.shutdown`). A second Ctrl-C raises."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag.is_set():
            raise KeyboardInterrupt
        flag.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)
