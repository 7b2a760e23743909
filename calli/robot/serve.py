"""The emulator's two transports: an in-memory serial-like port for fast unit tests, and a real
pseudo-terminal served from a thread, which pyserial opens like a USB port."""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
from collections import deque
from typing import Protocol


class DobotEmulator(Protocol):
    """What the transports need of :class:`calli.robot.emulator.DobotEmulator` (a protocol,
    so that this module does not import the emulator that imports it)."""

    disconnected: bool
    baud: int

    def handle_bytes(self, data: bytes) -> list[bytes]: ...


class PtyServer:
    """Serves an emulator's protocol on a pseudo-terminal from a daemon thread."""

    def __init__(self, emulator: DobotEmulator) -> None:
        self.emulator = emulator
        self._thread: threading.Thread | None = None
        self._fds: dict[str, int] = {}

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> str:
        """Serve on a new pseudo-terminal; returns the path a client opens."""
        if self._thread is not None:
            raise RuntimeError("emulator already started")
        import tty  # POSIX only, like os.openpty

        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, whatever opens it
        wake_r, wake_w = os.pipe()
        self._fds = {"master": master, "slave": slave, "wake_r": wake_r, "wake_w": wake_w}
        self._thread = threading.Thread(target=self._serve, name="dobot-emulator", daemon=True)
        self._thread.start()
        return os.ttyname(slave)

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        with contextlib.suppress(OSError):
            os.write(self._fds["wake_w"], b"x")
        thread.join(timeout=2.0)
        for name in list(self._fds):
            self._close(name)

    def _close(self, name: str) -> None:
        fd = self._fds.pop(name, None)
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def _serve(self) -> None:
        master, wake_r = self._fds["master"], self._fds["wake_r"]
        emu = self.emulator
        while True:
            ready, _, _ = select.select([master, wake_r], [], [], 0.5)
            if wake_r in ready:
                return
            if master not in ready:
                continue
            if emu.disconnected:
                # The request after the last answered one: vanish like a pulled cable, so the
                # client's read fails. Closing both ends any earlier could lose the last reply.
                self._close("master")
                self._close("slave")
                return
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            chunks = emu.handle_bytes(data)
            if emu.baud:
                time.sleep((len(data) + sum(map(len, chunks))) * 10 / emu.baud)
            try:
                for chunk in chunks:
                    os.write(master, chunk)
            except OSError:
                return


class EmulatedSerial:
    """In-memory stand-in for ``serial.Serial``: replies are ready as soon as a write returns.

    ``read`` never joins two reply chunks, so split-reply faults really arrive byte by byte.
    After a disconnect fault, reads (once the buffer is empty) and writes raise ``OSError``,
    like pyserial's ``SerialException`` on a vanished USB device.
    """

    def __init__(self, emulator: DobotEmulator, timeout: float | None = 0.01) -> None:
        self.emulator = emulator
        self.timeout = timeout
        self.is_open = True
        self._chunks: deque[bytes] = deque()

    def _check(self) -> None:
        if not self.is_open:
            raise OSError(errno.EBADF, "port is closed")
        if self.emulator.disconnected:
            raise OSError(errno.EIO, "emulated robot disconnected")

    def write(self, data: bytes) -> int:
        self._check()
        self._chunks.extend(self.emulator.handle_bytes(bytes(data)))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        if not self._chunks:
            self._check()
            if self.timeout:
                time.sleep(min(self.timeout, 0.01))  # what a real port does with nothing to read
            return b""
        chunk = self._chunks.popleft()
        if len(chunk) > size:
            self._chunks.appendleft(chunk[size:])
        return chunk[:size]

    @property
    def in_waiting(self) -> int:
        return len(self._chunks[0]) if self._chunks else 0

    def reset_input_buffer(self) -> None:
        self._chunks.clear()

    def close(self) -> None:
        self.is_open = False
