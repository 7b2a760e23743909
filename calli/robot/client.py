"""Stop-and-wait client for the Dobot Magician over any serial-like port.

The port only needs ``read(n)``, ``write(b)`` and, ideally, ``timeout``, ``in_waiting`` and
``reset_input_buffer()``: a pyserial ``Serial``, ``serial.serial_for_url("loop://")`` or the
emulator's in-memory port. Constructors never touch the port; the first request does. One
request is outstanding at a time, as in the official DLL: send, read until the reply with the
same id arrives, re-send a bounded number of times, then raise a typed error.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Sequence
from typing import Any, Protocol

from calli.errors import CorruptReply, PortError, RobotAlarm, RobotTimeout
from calli.robot import commands as c
from calli.robot.protocol import Frame, FrameDecoder

_MISSING = object()


class SerialLike(Protocol):
    """What the client needs from a port (pyserial's ``Serial`` has it all)."""

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...


def open_port(path: str, baud: int = 115200, timeout: float = 0.01) -> Any:
    """Open a serial port (or a pyserial URL such as ``loop://``) for :class:`DobotClient`.

    ``timeout`` is the port's read timeout in seconds; keep it short, the client keeps its own
    per-request deadline. Raises :class:`PortError` with a one-line message.
    """
    import serial  # pyserial; imported here so the codec and the emulator work without it

    if "://" not in path and path.startswith("/") and not os.path.exists(path):
        raise PortError(f"serial port {path} does not exist (is the robot plugged in and on?)")
    try:
        return serial.serial_for_url(path, baudrate=baud, timeout=timeout)
    except (OSError, ValueError) as exc:  # SerialException is an OSError
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise PortError(f"cannot open serial port {path}: {first}") from None


class DobotClient:
    """Typed requests to a Magician. Queued commands return their uint64 queue index.

    ``timeout_s`` bounds the wait for each reply and ``retries`` the re-sends after a lost or
    corrupt one. Relative moves are never re-sent, since a lost reply may mean the first copy
    was queued and a second would move the arm twice. ``poll_s`` is the interval of the
    polling loops (queue full, waiting for an index), the only places the client sleeps.
    """

    def __init__(
        self,
        port: SerialLike,
        *,
        timeout_s: float = 1.0,
        retries: int = 2,
        poll_s: float = 0.01,
        queue_wait_s: float = 30.0,
    ) -> None:
        self.port = port
        self.timeout_s, self.retries = timeout_s, retries
        self.poll_s, self.queue_wait_s = poll_s, queue_wait_s
        self._decoder = FrameDecoder()
        self._left_space = 0  # cached free queue slots; 0 means "ask before queueing"
        self._port_ready = False
        self._dirty = False
        self.resends = 0
        self.duplicates = 0  # queued commands that a re-send probably queued twice
        self.last_index: int | None = None

    @classmethod
    def open(cls, path: str, baud: int = 115200, **options: Any) -> DobotClient:
        """Open ``path`` with :func:`open_port` and wrap it."""
        return cls(open_port(path, baud), **options)

    def close(self) -> None:
        """Close the port."""
        close = getattr(self.port, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> DobotClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- transport ------------------------------------------------------------------------

    def _prepare_port(self) -> None:
        # A port that blocks forever (timeout None) or for long would defeat our deadlines.
        self._port_ready = True
        timeout = getattr(self.port, "timeout", 0.0)
        if timeout is None or timeout > self.timeout_s:
            with contextlib.suppress(AttributeError, ValueError):
                self.port.timeout = self.poll_s  # type: ignore[attr-defined]

    def _in_waiting(self) -> int:
        try:
            return int(getattr(self.port, "in_waiting", 0))
        except OSError as exc:
            raise PortError(f"lost the serial connection to the robot: {exc}") from None

    def _discard_stale(self) -> None:
        """Drop late replies left over from an earlier timeout, so they cannot answer this one."""
        if not (self._dirty or self._in_waiting()):
            return
        reset = getattr(self.port, "reset_input_buffer", None)
        try:
            if reset is not None:
                reset()
            else:
                while self._in_waiting():
                    self.port.read(self._in_waiting())
        except OSError as exc:
            raise PortError(f"lost the serial connection to the robot: {exc}") from None
        self._decoder.clear()
        self._dirty = False

    def _await(self, command: c.Command, frame: Frame, queued: bool) -> tuple[Any, bool]:
        """Read until the matching reply or the deadline; returns (value or _MISSING, corrupt)."""
        deadline = time.monotonic() + self.timeout_s
        dropped = self._decoder.dropped
        corrupt = False
        while True:
            try:
                data = self.port.read(self._in_waiting() or 1)
            except OSError as exc:
                raise PortError(f"lost the serial connection to the robot: {exc}") from None
            for reply in self._decoder.feed(data) if data else ():
                if reply.id != frame.id or reply.rw != frame.rw:
                    corrupt = True  # a stale or foreign reply: keep listening
                    continue
                try:
                    return command.parse_reply(reply, queued=queued), corrupt
                except CorruptReply:
                    corrupt = True
            corrupt = corrupt or self._decoder.dropped != dropped
            if time.monotonic() >= deadline:
                return _MISSING, corrupt

    def request(self, command: c.Command, *, queued: bool = False) -> Any:
        """Send one command and return what its reply carries (see ``Command.parse_reply``).

        Raises :class:`RobotTimeout` when nothing usable came back after the retries,
        :class:`CorruptReply` when only corrupt or mismatched replies did, and
        :class:`PortError` when the port itself fails (e.g. the USB cable was pulled).
        """
        if not self._port_ready:
            self._prepare_port()
        frame = command.request(queued=queued)
        wire = frame.encode()
        may_resend = not queued or command.idempotent
        tries = 1 + (max(0, self.retries) if may_resend else 0)
        corrupt = False
        for attempt in range(tries):
            self._discard_stale()
            try:
                self.port.write(wire)
            except OSError as exc:
                raise PortError(f"lost the serial connection to the robot: {exc}") from None
            value, bad = self._await(command, frame, queued)
            corrupt = corrupt or bad
            if value is not _MISSING:
                if queued:
                    self._note_index(value, resent=attempt > 0)
                return value
            self._dirty = True
            if attempt + 1 < tries:
                self.resends += 1
        name = type(command).__name__
        caveat = "" if may_resend else "; not re-sent, it may already be queued"
        if corrupt:
            raise CorruptReply(
                f"{name}: only corrupt or mismatched replies after {tries} tries{caveat}"
            )
        raise RobotTimeout(
            f"{name}: no reply within {self.timeout_s:g} s after {tries} tries{caveat}"
        )

    def _note_index(self, index: int, *, resent: bool) -> None:
        last = self.last_index
        if resent and last is not None and index > last + 1:
            self.duplicates += index - last - 1
        self.last_index = index

    def queue(self, command: c.Command) -> int:
        """Queue ``command`` once the robot has room for it; returns its queue index."""
        self._reserve_slot()
        index = self.request(command, queued=True)
        self._left_space -= 1
        return index

    def _reserve_slot(self) -> None:
        # Like the official DLL: trust the cached count, ask the robot only when it runs out.
        if self._left_space > 0:
            return
        deadline = time.monotonic() + self.queue_wait_s
        while True:
            self._left_space = self.left_space()
            if self._left_space > 0:
                return
            self.check_alarms()  # an alarm pauses the queue, which then never drains
            if time.monotonic() >= deadline:
                raise RobotTimeout(
                    f"the robot's motion queue stayed full for {self.queue_wait_s:g} s"
                )
            time.sleep(self.poll_s)

    def _set(self, command: c.Command, queued: bool) -> int | None:
        if queued:
            return self.queue(command)
        self.request(command)
        return None

    # ---- state ----------------------------------------------------------------------------

    def get_pose(self) -> c.Pose:
        """Where the arm is now (Cartesian and joints)."""
        return self.request(c.GetPose())

    def alarms(self) -> frozenset[int]:
        """The alarm codes currently raised (empty when all is well)."""
        return self.request(c.GetAlarmsState())

    def clear_alarms(self) -> None:
        """Clear every alarm (id 20 with rw=1, not the id 21 some libraries use)."""
        self.request(c.ClearAllAlarmsState())

    def check_alarms(self) -> None:
        """Raise :class:`RobotAlarm` if any alarm is set."""
        codes = self.alarms()
        if codes:
            raise RobotAlarm(f"robot alarm: {c.describe_alarms(codes)}", tuple(sorted(codes)))

    def current_index(self) -> int:
        """The queue index the robot has reached."""
        return self.request(c.GetQueuedCmdCurrentIndex())

    def left_space(self) -> int:
        """Free slots in the robot's motion queue."""
        return self.request(c.GetQueuedCmdLeftSpace())

    def wait_for_index(self, index: int, timeout_s: float = 60.0, *, alarms: bool = True) -> None:
        """Poll until the queue reaches ``index``. Raises :class:`RobotAlarm` as soon as an alarm
        shows up (the queue would never get there) and :class:`RobotTimeout` at the deadline."""
        deadline = time.monotonic() + timeout_s
        while True:
            reached = self.current_index()
            if reached >= index:  # >=, not ==: a later poll may skip past the exact value
                return
            if alarms:
                self.check_alarms()
            if time.monotonic() >= deadline:
                raise RobotTimeout(
                    f"queue index {index} not reached within {timeout_s:g} s (at {reached})"
                )
            time.sleep(self.poll_s)

    # ---- queue control (always immediate: an alarm pauses the queue) -----------------------

    def start_queue(self) -> None:
        """Run the motion queue."""
        self.request(c.SetQueuedCmdStartExec())

    def stop_queue(self) -> None:
        """Pause the queue after the current command."""
        self.request(c.SetQueuedCmdStopExec())

    def force_stop(self) -> None:
        """Emergency stop: halt the current motion now and pause the queue."""
        self.request(c.SetQueuedCmdForceStopExec())
        self._left_space = 0

    def clear_queue(self) -> None:
        """Discard everything queued."""
        self.request(c.SetQueuedCmdClear())
        self._left_space = 0

    # ---- settings -------------------------------------------------------------------------

    def set_home_params(
        self, x_mm: float, y_mm: float, z_mm: float, r_deg: float = 0.0, *, queued: bool = False
    ) -> int | None:
        """Where :meth:`home` goes."""
        return self._set(c.SetHOMEParams(x_mm, y_mm, z_mm, r_deg), queued)

    def set_ptp_joint_params(
        self,
        velocity_deg_s: Sequence[float],
        acceleration_deg_s2: Sequence[float],
        *,
        queued: bool = False,
    ) -> int | None:
        """Per-joint PTP velocity and acceleration (four values each)."""
        command = c.SetPTPJointParams(tuple(velocity_deg_s), tuple(acceleration_deg_s2))  # type: ignore[arg-type]
        return self._set(command, queued)

    def set_ptp_coordinate_params(
        self,
        xyz_velocity_mm_s: float,
        xyz_acceleration_mm_s2: float,
        r_velocity_deg_s: float = 200.0,
        r_acceleration_deg_s2: float = 200.0,
        *,
        queued: bool = False,
    ) -> int | None:
        """Cartesian PTP velocity and acceleration."""
        command = c.SetPTPCoordinateParams(
            xyz_velocity_mm_s, r_velocity_deg_s, xyz_acceleration_mm_s2, r_acceleration_deg_s2
        )
        return self._set(command, queued)

    def set_ptp_jump_params(
        self, jump_height_mm: float, z_limit_mm: float, *, queued: bool = False
    ) -> int | None:
        """Lift height of JUMP moves and the z they never exceed."""
        return self._set(c.SetPTPJumpParams(jump_height_mm, z_limit_mm), queued)

    def set_ptp_common_params(
        self, velocity_ratio_pct: float, acceleration_ratio_pct: float, *, queued: bool = False
    ) -> int | None:
        """Global PTP speed ratios in percent."""
        return self._set(c.SetPTPCommonParams(velocity_ratio_pct, acceleration_ratio_pct), queued)

    def set_cp_params(
        self,
        plan_acceleration_mm_s2: float,
        junction_velocity_mm_s: float,
        acceleration_or_period: float,
        real_time_track: bool = False,
        *,
        queued: bool = False,
    ) -> int | None:
        """Continuous-path planner settings."""
        command = c.SetCPParams(
            plan_acceleration_mm_s2, junction_velocity_mm_s, acceleration_or_period, real_time_track
        )
        return self._set(command, queued)

    # ---- motion (queued) ------------------------------------------------------------------

    def home(self) -> int:
        """Queue homing; needed after power-up because the base encoder is incremental."""
        return self.queue(c.SetHOMECmd())

    def ptp(
        self,
        x_mm: float,
        y_mm: float,
        z_mm: float,
        r_deg: float = 0.0,
        mode: c.PTPMode = c.PTPMode.MOVL_XYZ,
    ) -> int:
        """Queue a point-to-point move (joint angles in the *_ANGLE modes)."""
        return self.queue(c.SetPTPCmd(c.PTPMode(mode), x_mm, y_mm, z_mm, r_deg))

    def cp(
        self, x_mm: float, y_mm: float, z_mm: float, velocity_mm_s: float, absolute: bool = True
    ) -> int:
        """Queue one continuous-path point; consecutive points blend into one stroke."""
        mode = c.CPMode.ABSOLUTE if absolute else c.CPMode.RELATIVE
        return self.queue(c.SetCPCmd(mode, x_mm, y_mm, z_mm, velocity_mm_s))

    def wait_ms(self, duration_ms: int) -> int:
        """Queue a pause, e.g. to let ink flow at a stroke's start."""
        return self.queue(c.SetWAITCmd(int(duration_ms)))
