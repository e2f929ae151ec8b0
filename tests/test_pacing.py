"""The loop's priority reaches every thread of its process: a thread left behind that takes the GIL makes the loop
wait for it whenever the browser preempts it (measured: 1-6 ms late wake-ups)."""

from __future__ import annotations

import multiprocessing as mp
import os
import threading


def _raise_with_a_thread_started_before(out) -> None:
    from app.server.pacing import raise_priority

    started, done = threading.Event(), threading.Event()
    thread = threading.Thread(target=lambda: (started.set(), done.wait()), daemon=True)
    thread.start()
    started.wait()
    said = raise_priority()
    policies = {}
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        policies[tid] = (os.sched_getscheduler(tid), os.getpriority(os.PRIO_PROCESS, tid))
    done.set()
    out.put((said, threading.get_native_id(), thread.native_id, policies))


def test_every_thread_of_the_loop_process_gets_its_priority():
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    child = ctx.Process(target=_raise_with_a_thread_started_before, args=(out,))
    child.start()
    try:
        said, main, other, policies = out.get(timeout=60)
    finally:
        child.join(timeout=60)
        if child.is_alive():
            child.kill()
    assert policies[other] == policies[main], (said, policies)
    if said.startswith("SCHED_FIFO"):
        assert policies[main][0] == os.SCHED_FIFO
    elif said.startswith("nice"):
        assert policies[main][1] == int(said.split()[1]) < 0
