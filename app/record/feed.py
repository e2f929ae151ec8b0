"""The loop's side of recording: the feed of step and command records to the recorder process.

It keeps the accepted commands since the loop started (the prelude a replay needs to rebuild the state a
recording begins in), batches the steps (one queue put per step cost the loop more than building the records)
and pickles each batch itself, so that the queue's feeder thread only writes bytes instead of pickling under the
GIL the loop's next step waits for. It only observes: nothing here reaches back into the loop.
"""

from __future__ import annotations

import pickle

from app.record.records import CommandRecord

CONTROL_COMMANDS = ("StartRecording", "StopRecording")  # about the file, not the motion: not in the prelude


class RecorderFeed:
    BATCH = 10  # steps per queue put

    def __init__(self, queue, log: list[dict] | None = None):
        self.queue = queue
        self.log: list[dict] = [] if log is None else log
        self.path = ""
        self.queued = 0  # items put on the queue so far
        self._batch: list[tuple] = []

    def _put(self, item) -> None:
        self.queue.put(item)
        self.queued += 1

    def step(self, packed: tuple) -> None:
        """One step's record, packed (`StepRecord.unpack` reads it)."""
        self._batch.append(packed)
        if len(self._batch) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        if self._batch:
            self._put(("steps", pickle.dumps(self._batch, protocol=pickle.HIGHEST_PROTOCOL)))
            self._batch = []

    def command(self, rec: CommandRecord) -> None:
        if rec.ok and rec.name not in CONTROL_COMMANDS:
            self.log.append(rec.to_json())
        if self.path:
            self.flush()  # steps and commands reach the file in the order they happened
            self._put(rec)

    def plan(self, event: dict) -> None:
        """The live planner's answer in the last step (`TeleopSession.plan_event`), after that step's record."""
        if self.path:
            self.flush()
            self._put(("plan", event))

    def start(self, path: str, metadata: dict) -> str:
        """A new file (closing the one open); `metadata` should carry `prelude=list(feed.log)`."""
        if self.path:
            self.stop()
        self._batch = []
        self._put(("open", path, metadata))
        self.path = path
        return path

    def stop(self) -> str:
        path, self.path = self.path, ""
        if path:
            self.flush()
            self._put(("close",))
        return path

    def abandon(self) -> None:
        """The recorder failed: nothing more is queued for this file (the commands still go to the log)."""
        self.path = ""
        self._batch = []
