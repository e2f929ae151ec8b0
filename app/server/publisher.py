"""Snapshots into the shared-memory channel without overrunning the loop's periods.

At 1 kHz a period has no room for a snapshot per step (building, pickling and the timing statistics cost about as
much as the compiled step itself): snapshots go out at `publish_hz` at most, those with the capsule view and the
active constraints (`detail`, the costly part) at `detail_hz` at most, in the idle part of the periods; one at once
after every command (light while stepping, the detailed one next), and a detailed one whenever the session stops
stepping.
"""

from __future__ import annotations

import time

from app.ipc.channel import LatestValue
from app.server.pacing import Pacer
from app.server.snapshot import Snapshot


class Publisher:
    """Snapshots into the channel without overrunning the loop's periods.

    The work comes in units that each fit the idle part of a period: a light snapshot (built and written), or a
    detailed one (the capsule view, the active constraints) in two periods, built in one and written in the next.
    A unit goes when due and when what is left of the period exceeds what it has been costing (a decaying maximum),
    or when overdue by 4 of its periods.
    """

    def __init__(self, session, pacer: Pacer, channel: LatestValue, priority: str, publish_hz: float,
                 detail_hz: float):
        self.session, self.pacer, self.channel, self.priority = session, pacer, channel, priority
        self.min_publish, self.min_detail = 1.0 / publish_hz, 1.0 / min(detail_hz, publish_hz)
        self.cost = {"light": 0.0, "build": 0.0, "write": 0.0}  # s
        self.pending: Snapshot | None = None  # built, to be written
        self.seq = self.last_id = 0
        self.last = self.last_detail = 0.0  # when the last snapshot was written, the last detailed one built
        self.annotate = None  # what the loop adds to every snapshot it writes (the recorder's state)

    def _write(self, snap: Snapshot) -> None:
        self.seq += 1
        snap.timing = self.pacer.timing(1.0 / self.session.settings.dt)
        snap.timing.priority = self.priority
        snap.seq, snap.wall_time, snap.last_command_id = self.seq, time.time(), self.last_id
        if self.annotate is not None:
            self.annotate(snap)
        self.channel.write(snap)
        self.last = time.perf_counter()

    def _timed(self, unit: str, work) -> None:
        t0 = time.perf_counter()
        work()
        self.cost[unit] = max(time.perf_counter() - t0, 0.95 * self.cost[unit])

    def now(self) -> None:
        """A detailed snapshot at once (at the start, when the stepping stops, a fault)."""
        self.pending = None
        self._write(self.session.snapshot(detail=True))
        self.last_detail = self.last

    def after_commands(self) -> None:
        """What commands changed, at once: while stepping, in a light snapshot (targets, run state, settings are
        in it), the detailed one due at the next idle part of a period (at once, a detailed snapshot took 1.4 ms
        and the step after it overran its period: half the overruns left in `bench --mpc`); at rest, detailed."""
        if not self.session.wants_step():
            self.now()
            return
        self.pending = None
        self._timed("light", lambda: self._write(self.session.snapshot(detail=False)))
        self.last_detail = self.last - self.min_detail  # due, not overdue

    def after_step(self, now: float) -> None:
        if not self.session.wants_step():
            self.now()
            return
        left = self.pacer.due - now

        def fits(unit: str, since: float, every: float) -> bool:
            return left > self.cost[unit] or since > 4 * every

        if self.pending is not None:
            if fits("write", now - self.last_detail, self.min_detail):
                snap, self.pending = self.pending, None
                self._timed("write", lambda: self._write(snap))
        elif now - self.last_detail >= self.min_detail and fits("build", now - self.last_detail, self.min_detail):
            self.last_detail = now
            self._timed("build", self._build)
        elif now - self.last >= self.min_publish and fits("light", now - self.last, self.min_publish):
            self._timed("light", lambda: self._write(self.session.snapshot(detail=False)))

    def _build(self) -> None:
        self.pending = self.session.snapshot(detail=True)
