"""`python -m app.sweep.supervisor DRIVER_PID TEMP_DIR RAY_START_COMMAND...`: runs a local Ray head for a sweep
driver and stops it when the driver is gone.

The head runs in a session of its own; this process prints `ready` once Ray says it started, then waits for
its stdin (a pipe from the driver) to close, which happens when the driver exits, is interrupted or is
SIGKILLed, and then stops every process of the head's session and removes TEMP_DIR.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

from app.sweep.cluster import START_TIMEOUT_S, kill_session, remove_dir

READY = "Ray runtime started"


def main(argv: list[str]) -> int:
    driver_pid, temp_dir, cmd = int(argv[0]), argv[1], argv[2:]
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides when to stop
    log_path = os.path.join(temp_dir, "ray_start.log")
    with open(log_path, "w") as log:
        head = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    closed = threading.Event()

    def watch_stdin() -> None:
        sys.stdin.read()
        closed.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not closed.is_set():
            with open(log_path) as f:
                text = f.read()
            if READY in text:
                print("ready", flush=True)
                break
            if head.poll() is not None or time.monotonic() > deadline:
                print(f"ray start ended: {text[-2000:]!r}", flush=True)
                return 1
            closed.wait(0.2)
        while not closed.wait(1.0):
            try:
                os.kill(driver_pid, 0)
            except OSError:
                break
    finally:
        kill_session(head.pid, grace_s=1.0)  # nothing to save: the driver has its results
        head.wait()
        remove_dir(temp_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
