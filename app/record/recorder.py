"""The recorder process: it drains a lossless queue of step and command records from the loop and writes them
to MCAP, so that writing and compressing never run on the loop's time. It only observes.

Queue items: `("open", path, metadata)` starts a file, then `("steps", pickled [packed steps])` and
`CommandRecord`s, then `("close",)` finishes it (and its path is reported on `finished`); `STOP` ends the
process.
"""

from __future__ import annotations

import pickle
import queue
from pathlib import Path

from app.record.mcap_file import SessionWriter
from app.record.records import CommandRecord, StepRecord

STOP = "stop"


def _recorder_main(items, finished) -> None:
    import os

    parent = os.getppid()
    writer = None

    def finish() -> None:
        if writer is not None:
            writer.close()
            finished.put((str(writer.path), True, f"{writer.steps} steps"))

    try:
        while True:
            try:
                item = items.get(timeout=0.5)
            except queue.Empty:
                if writer is not None:
                    writer.maybe_flush()
                if os.getppid() != parent:  # the app is gone: close the file properly and stop
                    break
                continue
            if item == STOP:
                break
            kind = item[0] if isinstance(item, tuple) and item else None
            if kind == "open":
                finish()
                try:
                    writer = SessionWriter(item[1], item[2])
                except OSError as e:
                    finished.put((item[1], False, f"cannot write: {e.strerror or e}"))
                    writer = None
            elif kind == "close":
                finish()
                writer = None
            elif writer is None:
                continue
            elif kind == "steps":
                for packed in pickle.loads(item[1]):  # the loop's own bytes, pickled in its flush
                    writer.step(StepRecord.unpack(packed))
            elif isinstance(item, CommandRecord):
                writer.command(item)
    finally:
        finish()


class RecorderProcess:
    """Started by the loop's owner (a daemonic loop process may not start processes); the loop `put`s into
    `queue`. Nothing is dropped: the queue is unbounded, and `close` waits until everything queued is on disk."""

    def __init__(self, ctx):
        self.queue = ctx.Queue()
        self.finished = ctx.Queue()
        self._process = ctx.Process(target=_recorder_main, args=(self.queue, self.finished),
                                    name="orbit-teleop-recorder", daemon=True)
        self._process.start()

    def close(self, timeout: float = 60.0) -> None:
        self.queue.put(STOP)
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.kill()


def recording_name(name: str) -> str:
    """A file name for the record directory (no directories, `.mcap` added)."""
    from app.config.errors import ConfigError

    name = name.strip()
    if not name:
        import time

        return time.strftime("session-%Y%m%d-%H%M%S.mcap")
    if Path(name).name != name or name.startswith("."):
        raise ConfigError("StartRecording", f"{name!r} must be a plain file name")
    return name if name.endswith(".mcap") else name + ".mcap"
