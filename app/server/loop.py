"""The server loop: a `TeleopSession` stepped at a fixed rate on simulation time, in its own process.

A UI in the same process as the controller stalls it (a 30 Hz viser publisher pushed a 500 Hz loop's period
p99 to 13.8 ms; in its own process 2.0 ms, see ../shared/NOTES.md). So the session lives in a child process
(`app.server.child`): commands go in through a queue and are applied between two steps; the newest snapshot
comes out through a shared-memory latest-value channel that never blocks the loop. `LoopProcess` is the one
client interface, used alike by the viser app, the tests and scripts (headless: nothing here imports a UI).
Pacing is in `app.server.pacing`, publishing in `app.server.publisher`, the recorder feed in `app.record.feed`.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import threading
import time
from collections import deque

import numpy as np

from app.config.errors import ConfigError
from app.ipc.channel import LatestValue
from app.record.recorder import blocked_stop_signals, describe_exit
from app.server import commands as cmd
from app.server.child import run_loop
from app.server.snapshot import Snapshot
from app.server.spec import STARTUP_ID, LoopSpec, check_control_idle, check_speed

__all__ = ["LoopProcess", "LoopSpec", "check_control_idle", "check_speed"]


class LoopProcess:
    """Starts the loop process and talks to it: `send` commands, read the `latest` snapshot, collect replies.

    Thread-safe: a UI's callbacks may send from several threads while another drains the replies.
    """

    def __init__(self, spec: LoopSpec | None = None):
        self.spec = spec or LoopSpec()
        check_speed(self.spec.speed)
        ctx = mp.get_context("spawn")
        self._commands = ctx.Queue()
        self._replies = ctx.Queue()
        self._stop = ctx.Event()
        self._channel = LatestValue()
        recording = bool(self.spec.record_path or self.spec.record_dir)
        self._finished = ctx.Queue() if recording else None  # the recorder's closed files, from the loop's recorder
        self._finished_closed = False
        self._closed_files: list[tuple[str, bool, str]] = []
        # Not daemonic: the loop starts its recorder (and a new one if it dies); it stops when told, or when this
        # process is gone.
        self._process = ctx.Process(target=run_loop, name="orbit-teleop-loop",
                                    args=(self.spec, self._commands, self._replies, self._channel.name, self._stop,
                                          self._finished),
                                    daemon=False)
        self._lock = threading.Lock()
        self._next_id = STARTUP_ID
        self._received: dict[int, cmd.Reply] = {}
        self._unclaimed: deque[cmd.Reply] = deque(maxlen=1000)
        self._waited: set[int] = set()

    def start(self, timeout: float = 120.0) -> LoopProcess:
        """Starts the process and waits until its session is built; a bad robot or scenario raises ConfigError."""
        with blocked_stop_signals():
            self._process.start()
        self._waited.add(STARTUP_ID)
        reply = self._wait_reply(STARTUP_ID, timeout)
        if not reply.ok:
            self.close()
            key, _, reason = reply.message.partition(": ")
            raise ConfigError(key, reason) if reason else ConfigError("", reply.message)
        return self

    def __enter__(self) -> LoopProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def death(self) -> str:
        """Why the loop process is gone (its exit status or the signal that killed it)."""
        return describe_exit("the loop process", self._process.exitcode)

    def send(self, command, sender: str = "") -> int:
        with self._lock:
            self._next_id += 1
            cid = self._next_id
        self._commands.put(cmd.Envelope(cid, command, sender))
        return cid

    def request(self, command, timeout: float = 10.0, sender: str = "") -> cmd.Reply:
        """Sends and waits for the reply."""
        with self._lock:
            self._next_id += 1
            cid = self._next_id
            self._waited.add(cid)
        self._commands.put(cmd.Envelope(cid, command, sender))
        return self._wait_reply(cid, timeout)

    def _wait_reply(self, cid: int, timeout: float) -> cmd.Reply:
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                if cid in self._received:
                    self._waited.discard(cid)
                    return self._received.pop(cid)
            self._pump(min(0.05, max(0.0, deadline - time.monotonic())))
            if not self._process.is_alive():
                self._pump(1.0)  # a reply put just before the process exited may still be on its way
                with self._lock:
                    if cid in self._received:
                        continue
                    self._waited.discard(cid)
                raise RuntimeError(f"the loop process exited (code {self._process.exitcode})")
            if time.monotonic() > deadline:
                with self._lock:
                    self._waited.discard(cid)
                raise TimeoutError(f"no reply to command {cid} within {timeout} s")

    def _pump(self, timeout: float) -> None:
        try:
            reply = self._replies.get(timeout=timeout) if timeout > 0 else self._replies.get_nowait()
        except queue.Empty:
            return
        self._file(reply)

    def _file(self, reply: cmd.Reply) -> None:
        """A reply goes to whoever `request`s it, else to `replies()`."""
        with self._lock:
            if reply.id in self._waited:
                self._received[reply.id] = reply
            else:
                self._unclaimed.append(reply)

    def replies(self) -> list[cmd.Reply]:
        """Replies to commands sent with `send` (nobody waits for them), oldest first."""
        while True:
            try:
                self._file(self._replies.get_nowait())
            except queue.Empty:
                break
        with self._lock:
            out = list(self._unclaimed)
            self._unclaimed.clear()
        return out

    def finished_recordings(self) -> list[tuple[str, bool, str]]:
        """Recordings the recorder has closed since the last call: (path, ok, message)."""
        out, self._closed_files = self._closed_files, []
        while self._finished is not None and not self._finished_closed:
            try:
                out.append(self._finished.get_nowait())
            except queue.Empty:
                break
        return out

    def latest(self) -> Snapshot | None:
        return self._channel.read()

    def sequence(self) -> int:
        return self._channel.sequence()

    def wait_for(self, predicate, timeout: float = 30.0, poll: float = 0.01) -> Snapshot:
        """The first snapshot that satisfies `predicate`; TimeoutError with the last one seen otherwise."""
        deadline = time.monotonic() + timeout
        snap = None
        while time.monotonic() < deadline:
            snap = self.latest()
            if snap is not None and predicate(snap):
                return snap
            if not self._process.is_alive():
                raise RuntimeError(f"the loop process exited (code {self._process.exitcode})")
            time.sleep(poll)
        raise TimeoutError(f"condition not met within {timeout} s; last snapshot: "
                           f"{_describe(snap) if snap is not None else 'none'}")

    def close(self, timeout: float = 8.0) -> None:
        """Stops the loop, which first finishes an open recording with its index (within `timeout`, which a
        `docker stop`'s 10 s leave room for); a loop that does not stop by then is killed."""
        self._stop.set()
        if self._process.pid is not None:
            self._process.join(timeout)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(1.0)
        self._closed_files = self.finished_recordings()  # what the stop closed, still to be read
        self._finished_closed = True
        for q in (self._commands, self._replies, self._finished):
            if q is not None:
                q.close()
                q.cancel_join_thread()
        self._channel.close()

    def release(self) -> None:
        """After a forced stop (the process killed): the queues and the shared memory go, nothing waits."""
        for q in (self._commands, self._replies, self._finished):
            if q is not None:
                q.cancel_join_thread()
        self._channel.close()


def _describe(s: Snapshot) -> str:
    return (f"t={s.t:.2f} state={s.run_state} mode={s.mode} orientation_error={np.degrees(s.orientation_error):.3f}"
            f" deg feature_error={s.feature_error:.4f} status={s.qp_status} {s.message}")
