"""Latest-value channel between processes: one writer, any number of readers, no queue and no back-pressure.

The writer never waits for readers (a slow browser cannot stall the control loop) and readers always get the
newest complete value. A sequence lock in shared memory: the writer makes the counter odd, writes, makes it
even; a reader retries when the counter was odd or changed while it copied.
"""

from __future__ import annotations

import pickle
import time
from multiprocessing import shared_memory

_HEADER_BYTES = 16  # sequence, payload length: two native int64 words


class ChannelFull(ValueError):
    pass


class LatestValue:
    def __init__(self, name: str | None = None, size: int = 1 << 20, create: bool = True):
        if create:
            self._shm = shared_memory.SharedMemory(name=name, create=True, size=size + _HEADER_BYTES)
        else:
            self._shm = shared_memory.SharedMemory(name=name, create=False)
        if create:
            header = self._header()
            header[1] = 0
            header[0] = 0
        self.name = self._shm.name
        self.capacity = self._shm.size - _HEADER_BYTES
        self._owner = create
        self._seq = 0

    def _header(self) -> memoryview:
        """Each header word stored and loaded whole (aligned native int64): struct's "<q" writes byte by byte,
        and a reader could see a torn counter, e.g. 0 between 255 and 256. A fresh view per call, so no view
        outlives the mapping and `SharedMemory.close` never meets an exported buffer."""
        return self._shm.buf[:_HEADER_BYTES].cast("q")

    def write(self, value) -> None:
        payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        if len(payload) > self.capacity:
            raise ChannelFull(f"value of {len(payload)} bytes exceeds the channel's {self.capacity}")
        header = self._header()
        self._seq += 1
        header[0] = self._seq  # odd: writing
        header[1] = len(payload)
        self._shm.buf[_HEADER_BYTES:_HEADER_BYTES + len(payload)] = payload
        self._seq += 1
        header[0] = self._seq

    def sequence(self) -> int:
        return self._header()[0]

    def read(self, timeout: float = 0.5):
        """The newest value, or None if nothing was written yet. Retries while a write is under way."""
        buf, header = self._shm.buf, self._header()
        deadline = time.monotonic() + timeout
        while True:
            seq = header[0]
            if seq == 0:
                return None
            if seq % 2 == 0:
                n = header[1]
                payload = bytes(buf[_HEADER_BYTES:_HEADER_BYTES + n])
                if header[0] == seq:
                    return pickle.loads(payload)
            if time.monotonic() > deadline:
                raise TimeoutError("the channel's writer did not finish a write in time")
            time.sleep(0.0002)

    def read_new(self, seen: int) -> tuple[int, object] | None:
        """(sequence, value) when a value newer than sequence `seen` is complete now; None when there is nothing
        new or a write is under way. Never waits: a reader that must not block (the control loop reading the
        planner's plans) looks again later."""
        header = self._header()
        seq = header[0]
        if seq == 0 or seq == seen or seq % 2:
            return None
        n = header[1]
        payload = bytes(self._shm.buf[_HEADER_BYTES:_HEADER_BYTES + n])
        if header[0] != seq:
            return None
        return seq, pickle.loads(payload)

    def close(self) -> None:
        self._shm.close()
        if self._owner:
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
