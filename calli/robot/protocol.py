"""Dobot Magician frame codec (Communication Protocol V1.1.5). Bytes in, bytes out, no I/O.

A frame on the wire is ``AA AA | len | id | ctrl | params | chk`` where ``len = 2 + len(params)``
(always below 0xAA) and ``chk = (-sum(id, ctrl, params)) & 0xFF``. Keeping the codec free of
ports and clocks lets the client, the emulator and the fuzz tests share exactly one parser.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xaa\xaa"
#: ``len`` must be strictly below this; the robot's parser drops anything else.
LEN_LIMIT = 0xAA
#: id + ctrl take two bytes of ``len``, so params are at most 167 bytes.
MAX_PARAMS = LEN_LIMIT - 1 - 2
CTRL_RW = 0x01
CTRL_QUEUED = 0x02


def checksum(payload: bytes) -> int:
    """The byte that makes ``sum(payload) + chk`` vanish modulo 256."""
    return (-sum(payload)) & 0xFF


@dataclass(frozen=True)
class Frame:
    """One decoded protocol frame: command ``id``, ``ctrl`` bits and raw little-endian params."""

    id: int
    ctrl: int
    params: bytes = b""

    def __post_init__(self) -> None:
        if not 0 <= self.id <= 0xFF:
            raise ValueError(f"frame id {self.id} is not a byte")
        if not 0 <= self.ctrl <= 0xFF:
            raise ValueError(f"frame ctrl {self.ctrl} is not a byte")
        if len(self.params) > MAX_PARAMS:
            raise ValueError(f"frame params of {len(self.params)} bytes exceed {MAX_PARAMS}")
        object.__setattr__(self, "params", bytes(self.params))

    @property
    def rw(self) -> bool:
        """True for a set (write) request or its reply."""
        return bool(self.ctrl & CTRL_RW)

    @property
    def is_queued(self) -> bool:
        """True when the robot puts the command in its motion queue instead of running it now."""
        return bool(self.ctrl & CTRL_QUEUED)

    def encode(self) -> bytes:
        """The exact bytes to put on the wire."""
        payload = bytes((self.id, self.ctrl)) + self.params
        return HEADER + bytes((len(payload),)) + payload + bytes((checksum(payload),))


def encode_frame(id: int, ctrl: int, params: bytes = b"") -> bytes:
    """Shorthand for ``Frame(id, ctrl, params).encode()``."""
    return Frame(id, ctrl, params).encode()


class FrameDecoder:
    """Streaming parser: feed it whatever the port returned, get back the complete good frames.

    Bytes may arrive split anywhere or several frames at once. Garbage is skipped up to the next
    ``AA AA`` header. A frame whose length byte is 0xAA or more, or whose checksum fails, is
    dropped and counted; the search then restarts one byte after its header, so a real frame
    hidden behind a false header is still found.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_checksum = 0
        self.bad_length = 0
        self.skipped_bytes = 0
        self.frames = 0

    @property
    def dropped(self) -> int:
        """Frames thrown away so far (bad checksum plus impossible length)."""
        return self.bad_checksum + self.bad_length

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def clear(self) -> None:
        """Forget buffered bytes (counters are kept), e.g. before a fresh request."""
        self._buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        """Add ``data`` to the stream and return every frame it completed, in order."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # Keep a trailing AA: it may be the first half of the next header.
                keep = 1 if buf[-1:] == HEADER[:1] else 0
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 3:
                break
            length = buf[2]
            if length >= LEN_LIMIT or length < 2:
                self.bad_length += 1
                self._skip_one()
                continue
            end = 3 + length + 1
            if len(buf) < end:
                break
            if sum(buf[3:end]) & 0xFF:
                self.bad_checksum += 1
                self._skip_one()
                continue
            out.append(Frame(buf[3], buf[4], bytes(buf[5 : end - 1])))
            self.frames += 1
            del buf[:end]
        return out

    def _skip_one(self) -> None:
        self.skipped_bytes += 1
        del self._buf[:1]
