"""An in-memory, one-direction byte channel: what a UART wire is to the simulator."""

from __future__ import annotations


class BytePipe:
    """Bytes written at one end are read, in order, at the other; nothing is lost.

    ``capacity`` bounds what may wait unread (like a UART FIFO); bytes beyond it are
    dropped and counted, so a reader that stalls cannot make the writer grow memory.
    """

    def __init__(self, capacity: int = 1 << 16) -> None:
        self.capacity = capacity
        self.dropped = 0
        self._buf = bytearray()

    def write(self, data: bytes) -> None:
        room = self.capacity - len(self._buf)
        if len(data) > room:
            self.dropped += len(data) - max(room, 0)
            data = data[: max(room, 0)]
        self._buf += data

    def read(self) -> bytes:
        """Everything waiting, emptying the pipe."""
        data = bytes(self._buf)
        self._buf.clear()
        return data

    def __len__(self) -> int:
        return len(self._buf)
