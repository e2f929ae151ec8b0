"""The recorder process: it drains a lossless queue of step and command records from the loop and writes them
to MCAP, so that writing and compressing never run on the loop's time. It only observes.

The queue's first item is the session's metadata (the loop knows it once the session is built); then records,
until `STOP`.
"""

from __future__ import annotations

import queue
from pathlib import Path

from app.record.mcap_file import SessionWriter
from app.record.records import CommandRecord, StepRecord

STOP = "stop"


def _recorder_main(path: str, items, done) -> None:
    try:
        while True:
            try:
                metadata = items.get(timeout=1.0)
                break
            except queue.Empty:
                continue
        if metadata == STOP:
            return
        writer = SessionWriter(path, metadata)
        try:
            while True:
                try:
                    item = items.get(timeout=0.5)
                except queue.Empty:
                    writer.maybe_flush()
                    continue
                if item == STOP:
                    break
                if isinstance(item, tuple):
                    writer.step(StepRecord.unpack(item))
                elif isinstance(item, StepRecord):
                    writer.step(item)
                elif isinstance(item, CommandRecord):
                    writer.command(item)
        finally:
            writer.close()
    finally:
        done.set()


class RecorderProcess:
    """Started by the loop's owner (a daemonic loop process may not start processes); the loop `put`s into
    `queue`. Nothing is dropped: the queue is unbounded, and `close` waits until everything queued is on disk."""

    def __init__(self, ctx, path: str | Path):
        self.path = Path(path)
        self.queue = ctx.Queue()
        self._done = ctx.Event()
        self._process = ctx.Process(target=_recorder_main, args=(str(path), self.queue, self._done),
                                    name="orbit-teleop-recorder", daemon=True)
        self._process.start()

    def close(self, timeout: float = 60.0) -> None:
        self.queue.put(STOP)
        self._done.wait(timeout)
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.kill()
