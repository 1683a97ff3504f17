"""The stream `BagWriter` hands the mcap Writer: a file that counts the bytes written to it.

The crash-tolerant writer hands every finished chunk to the OS at once, so it must notice when
the mcap Writer has just closed one, which the Writer does not report; the count tells it.
"""

from __future__ import annotations

from typing import IO


class CountingFile:
    """A write-only file that knows its position without asking the OS.

    The mcap Writer writes to the stream only when it finishes a chunk (or a record outside
    chunks), so a changed position after `add_message` tells us that it just closed a full
    chunk, which must then be handed to the OS. Counting here saves an lseek per message.
    """

    def __init__(self, raw: IO[bytes]) -> None:
        self.raw = raw
        self.position = 0

    def write(self, data: bytes) -> int:
        written = self.raw.write(data)
        self.position += len(data)
        return written if written is not None else len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        self.raw.flush()
