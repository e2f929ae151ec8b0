"""Latest-value channel between processes: one writer, any number of readers, no queue and no back-pressure.

The writer never waits for readers (a slow browser cannot stall the control loop) and readers always get the
newest complete value. A sequence lock in shared memory: the writer makes the counter odd, writes, makes it
even; a reader retries when the counter was odd or changed while it copied.
"""

from __future__ import annotations

import pickle
import struct
import time
from multiprocessing import shared_memory

_HEADER = struct.Struct("<qq")  # sequence, payload length


class ChannelFull(ValueError):
    pass


class LatestValue:
    def __init__(self, name: str | None = None, size: int = 1 << 20, create: bool = True):
        if create:
            self._shm = shared_memory.SharedMemory(name=name, create=True, size=size + _HEADER.size)
            _HEADER.pack_into(self._shm.buf, 0, 0, 0)
        else:
            self._shm = shared_memory.SharedMemory(name=name, create=False)
        self.name = self._shm.name
        self.capacity = self._shm.size - _HEADER.size
        self._owner = create
        self._seq = 0

    def write(self, value) -> None:
        payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        if len(payload) > self.capacity:
            raise ChannelFull(f"value of {len(payload)} bytes exceeds the channel's {self.capacity}")
        buf = self._shm.buf
        self._seq += 1
        _HEADER.pack_into(buf, 0, self._seq, len(payload))  # odd: writing
        buf[_HEADER.size:_HEADER.size + len(payload)] = payload
        self._seq += 1
        _HEADER.pack_into(buf, 0, self._seq, len(payload))

    def sequence(self) -> int:
        return _HEADER.unpack_from(self._shm.buf, 0)[0]

    def read(self, timeout: float = 0.5):
        """The newest value, or None if nothing was written yet. Retries while a write is under way."""
        buf = self._shm.buf
        deadline = time.monotonic() + timeout
        while True:
            seq, n = _HEADER.unpack_from(buf, 0)
            if seq == 0:
                return None
            if seq % 2 == 0:
                payload = bytes(buf[_HEADER.size:_HEADER.size + n])
                if _HEADER.unpack_from(buf, 0)[0] == seq:
                    return pickle.loads(payload)
            if time.monotonic() > deadline:
                raise TimeoutError("the channel's writer did not finish a write in time")
            time.sleep(0.0002)

    def close(self) -> None:
        self._shm.close()
        if self._owner:
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
