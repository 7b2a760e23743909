"""A Dobot Magician that lives in software, so the client, the writer and their tests need no arm.

The core is sans-IO (:meth:`DobotEmulator.handle_bytes`: request bytes in, reply chunks out) and
sits behind two transports: an in-memory serial-like object for fast unit tests and a real
pseudo-terminal served from a thread, which pyserial opens like a USB port. It keeps a motion
queue with increasing uint64 indices, refuses targets outside :class:`Workspace` with alarm 0x11,
records where the pen touched the paper and renders that record to a PNG (line widths from z
through a callable, so a pressed brush draws wide). Faults can be injected (:class:`Faults`) to
exercise every error path of the client, :meth:`DobotEmulator.reconnect` plugs the cable
back in after a disconnect, keeping the queue and the drawing, and
:meth:`DobotEmulator.power_cycle` switches the arm off and on. Whether a queue clear restarts
the indices is left open by the protocol, so it is an option (``clear_resets_index``).
The arm's geometry lives in :mod:`calli.robot.workspace`, the pen and its picture in
:mod:`calli.robot.pen`, the transports in :mod:`calli.robot.serve`; all are re-exported here.
"""

from __future__ import annotations

import itertools
import math
import struct
import threading
import time
from collections import deque
from dataclasses import astuple, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calli.errors import CorruptReply
from calli.robot import commands as c
from calli.robot.pen import Motion, PenRecorder, png_bytes, render_touches, stamp_discs
from calli.robot.protocol import Frame, FrameDecoder
from calli.robot.serve import EmulatedSerial, PtyServer
from calli.robot.workspace import (
    ALARM_JOINT_LIMIT,
    ALARM_OUT_OF_WORKSPACE,
    MAGICIAN,
    Joints,
    Point,
    Workspace,
)

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "ALARM_JOINT_LIMIT",
    "ALARM_OUT_OF_WORKSPACE",
    "MAGICIAN",
    "DobotEmulator",
    "EmulatedSerial",
    "Faults",
    "Joints",
    "Point",
    "Workspace",
    "png_bytes",
    "stamp_discs",
]


def _frozen(values: Any) -> frozenset[int]:
    return frozenset(int(v) for v in values)


@dataclass(frozen=True)
class Faults:
    """Misbehaviour to inject. Command numbers count valid request frames from 1, re-sends
    included, so ``drop_reply={3}`` loses the reply to the third frame the emulator accepts."""

    drop_request: frozenset[int] = frozenset()  # ignore the frame, as if it arrived corrupt
    drop_reply: frozenset[int] = frozenset()  # run the command but send nothing back
    corrupt_reply: frozenset[int] = frozenset()  # flip the reply's checksum byte
    split_replies: bool = False  # write every reply one byte at a time
    disconnect_after: int | None = None  # answer this many commands, then vanish
    alarm_on: frozenset[int] = frozenset()  # raise ``alarm_code`` (and pause) on these commands
    alarm_code: int = 0x10

    def __post_init__(self) -> None:
        for name in ("drop_request", "drop_reply", "corrupt_reply", "alarm_on"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))


class _PlanRefused(Exception):
    def __init__(self, code: int, reason: str) -> None:
        self.code, self.reason = code, reason
        super().__init__(reason)


class DobotEmulator:
    """An emulated Magician. See the module docstring; every public method is thread-safe.

    ``time_scale=None`` executes queued motions instantly; a number runs them at simulated
    speed, that many times faster than real time. Motions only advance while the queue runs.
    ``baud`` paces the pty transport like a real serial line. Queued commands get indices from
    1; ``current_index`` is the index of the last finished command (0 before any). A full queue
    silently drops a queued command (counted in ``overflows``): the real behaviour is undocumented.
    The protocol does not say whether clearing the queue restarts its indices: by default they
    keep counting; ``clear_resets_index`` restarts them from 1, so both kinds can be tested.
    """

    def __init__(
        self,
        *,
        workspace: Workspace = MAGICIAN,
        paper_z_mm: float = 0.0,
        time_scale: float | None = None,
        queue_capacity: int = 64,
        home: c.HomeParams = c.HomeParams(200.0, 0.0, 50.0, 0.0),
        faults: Faults = Faults(),
        baud: int | None = None,
        clear_resets_index: bool = False,
    ) -> None:
        if time_scale is not None and time_scale <= 0:
            raise ValueError("time_scale must be positive or None")
        self.workspace, self.paper_z_mm, self.time_scale = workspace, paper_z_mm, time_scale
        self.queue_capacity, self.baud, self.faults = queue_capacity, baud, faults
        self.clear_resets_index = clear_resets_index
        self._lock = threading.RLock()
        self._decoder = FrameDecoder()
        self._home = home
        self._pose: Joints = (home.x_mm, home.y_mm, home.z_mm, home.r_deg)
        self._pen = PenRecorder(paper_z_mm, self._pose[:3])
        self._alarms: set[int] = set()
        self._queue: deque[tuple[int, c.Command, float]] = deque()
        self._current: Motion | None = None
        self._running = True
        self._free_at = 0.0
        self._next_index = 1
        self._done_index = 0
        self._ptp_coord = c.SetPTPCoordinateParams()
        self._ptp_common = c.SetPTPCommonParams()
        self._ptp_jump = c.SetPTPJumpParams()
        self._cp = c.SetCPParams()
        self.commands_received = 0
        self.queued = 0  # queued commands accepted, over the emulator's life
        self.overflows = 0
        self.ignored = 0
        self.disconnected = False
        self.last_alarm_reason = ""
        self.power_cycles = 0
        self._pty = PtyServer(self)

    # ---- state, for tests and previews -------------------------------------------------

    def set_faults(self, faults: Faults) -> None:
        """Replace the injected faults; command numbering keeps counting."""
        with self._lock:
            self.faults = faults

    def raise_alarm(self, code: int, reason: str = "injected") -> None:
        """Set an alarm bit and pause the queue, as the robot does."""
        with self._lock:
            self._alarms.add(code)
            self._running = False
            self.last_alarm_reason = reason

    @property
    def pose(self) -> c.Pose:
        with self._lock:
            self._advance()
            return self._pose_reply()

    @property
    def alarms(self) -> frozenset[int]:
        with self._lock:
            self._advance()
            return frozenset(self._alarms)

    @property
    def current_index(self) -> int:
        with self._lock:
            self._advance()
            return self._done_index

    @property
    def bad_frames(self) -> int:
        """Request frames dropped for a bad checksum or length."""
        return self._decoder.dropped

    @property
    def touches(self) -> list[list[Point]]:
        """Polylines (x_mm, y_mm, z_mm) the pen drew while at or below ``paper_z_mm``."""
        with self._lock:
            self._advance()
            return [list(s) for s in self._pen.strokes]

    def finish(self) -> None:
        """Complete every queued motion now, ignoring simulated time (stops at an alarm)."""
        with self._lock:
            self._advance(now=math.inf)

    # ---- protocol ------------------------------------------------------------------------

    def handle_bytes(self, data: bytes) -> list[bytes]:
        """Feed request bytes; return the reply bytes in the chunks they should be written."""
        with self._lock:
            out: list[bytes] = []
            if self.disconnected:
                return out
            for frame in self._decoder.feed(data):
                self.commands_received += 1
                self._answer(self.commands_received, frame, out)
                limit = self.faults.disconnect_after
                if limit is not None and self.commands_received >= limit:
                    self.disconnected = True
                    break
            return out

    def _answer(self, n: int, frame: Frame, out: list[bytes]) -> None:
        f = self.faults
        if n in f.drop_request:
            return
        if n in f.alarm_on:
            self.raise_alarm(f.alarm_code)
        reply = self._handle(frame)
        if reply is None or n in f.drop_reply:
            return
        wire = bytearray(reply.encode())
        if n in f.corrupt_reply:
            wire[-1] ^= 0xFF
        if f.split_replies:
            out.extend(bytes([b]) for b in wire)
        else:
            out.append(bytes(wire))

    def _handle(self, frame: Frame) -> Frame | None:
        try:
            cmd = c.parse_request(frame)
        except (ValueError, CorruptReply):
            self.ignored += 1
            return None  # a malformed request is dropped, like a bad checksum
        self._advance()
        if cmd is None or (frame.is_queued and not cmd.QUEUEABLE):
            self.ignored += 1
            return Frame(frame.id, frame.ctrl)
        if frame.is_queued:
            if len(self._queue) + (self._current is not None) >= self.queue_capacity:
                self.overflows += 1
                return None
            index, self._next_index = self._next_index, self._next_index + 1
            self._queue.append((index, cmd, time.monotonic()))
            self.queued += 1
            self._advance()
            return Frame(frame.id, frame.ctrl, struct.pack("<Q", index))
        return Frame(frame.id, frame.ctrl, self._immediate(cmd))

    def _immediate(self, cmd: c.Command) -> bytes:
        if isinstance(cmd, c.GetPose):
            return c.GetPose.pack_data(self._pose_reply())
        if isinstance(cmd, c.GetAlarmsState):
            return c.GetAlarmsState.pack_data(self._alarms)
        if isinstance(cmd, c.GetQueuedCmdCurrentIndex):
            return c.GetQueuedCmdCurrentIndex.pack_data(self._done_index)
        if isinstance(cmd, c.GetQueuedCmdLeftSpace):
            used = len(self._queue) + (self._current is not None)
            return c.GetQueuedCmdLeftSpace.pack_data(max(0, self.queue_capacity - used))
        if isinstance(cmd, c.GetHOMEParams):
            return c.GetHOMEParams.pack_data(self._home)
        if isinstance(cmd, c.ClearAllAlarmsState):
            self._alarms.clear()
        elif isinstance(cmd, c.SetQueuedCmdStartExec):
            if not self._running:
                self._running, self._free_at = True, time.monotonic()
        elif isinstance(cmd, c.SetQueuedCmdStopExec):
            self._running = False
        elif isinstance(cmd, c.SetQueuedCmdForceStopExec):
            self._force_stop()
        elif isinstance(cmd, c.SetQueuedCmdClear):
            self._queue.clear()
            if self.clear_resets_index:
                self._next_index, self._done_index = 1, 0
        elif not self._apply_setting(cmd):
            self.ignored += 1  # motions are only executed from the queue
        return b""

    def _apply_setting(self, cmd: c.Command) -> bool:
        if isinstance(cmd, c.SetPTPCoordinateParams):
            self._ptp_coord = cmd
        elif isinstance(cmd, c.SetPTPCommonParams):
            self._ptp_common = cmd
        elif isinstance(cmd, c.SetPTPJumpParams):
            self._ptp_jump = cmd
        elif isinstance(cmd, c.SetCPParams):
            self._cp = cmd
        elif isinstance(cmd, c.SetHOMEParams):
            self._home = c.HomeParams(*astuple(cmd))
        else:
            return isinstance(cmd, c.SetPTPJointParams)  # accepted, not modelled
        return True

    def _pose_reply(self) -> c.Pose:
        x, y, z, r = self._pose
        joints = self.workspace.inverse(x, y, z, r) or (0.0, 0.0, 0.0, 0.0)
        return c.Pose(x, y, z, r, *joints)

    # ---- queue execution -----------------------------------------------------------------

    def _advance(self, now: float | None = None) -> None:
        """Bring the queue up to ``now``: lazily, so no thread or timer is needed."""
        now = time.monotonic() if now is None else now
        while self._current is not None or (self._running and self._queue):
            if self._current is None:
                index, cmd, queued_at = self._queue.popleft()
                try:
                    motion = self._plan(index, cmd)
                except _PlanRefused as refused:
                    self.raise_alarm(refused.code, refused.reason)
                    return
                if motion is None:
                    self._done_index = index
                    continue
                motion.start_s = max(self._free_at, queued_at)
                self._current = motion
            motion = self._current
            scale = self.time_scale
            end = motion.start_s + (0.0 if scale is None else motion.duration_s / scale)
            if scale is None or now >= end:
                self._travel(motion.path[1:])
                self._current, self._done_index = None, motion.index
                self._free_at = end if math.isfinite(now) else time.monotonic()
                continue
            fraction = (now - motion.start_s) / (end - motion.start_s)
            self._pose = motion.split(max(0.0, fraction))[-1]
            return

    def _force_stop(self) -> None:
        motion = self._current
        if motion is not None and self.time_scale is not None:
            elapsed = (time.monotonic() - motion.start_s) * self.time_scale
            fraction = min(1.0, max(0.0, elapsed / motion.duration_s)) if motion.duration_s else 1.0
            self._pen_travel_from_start(motion, fraction)
            self._current, self._done_index = None, motion.index
        self._running = False

    def _pen_travel_from_start(self, motion: Motion, fraction: float) -> None:
        self._pose = motion.path[0]
        self._travel(motion.split(fraction)[1:])

    def _travel(self, points: list[Joints]) -> None:
        for p in points:
            self._pen.move(p[:3])
        if points:
            self._pose = points[-1]

    def _plan(self, index: int, cmd: c.Command) -> Motion | None:
        """The motion a queued command makes, or None for one that does not move."""
        start = self._pose
        if isinstance(cmd, c.SetWAITCmd):
            return Motion(index, [start], cmd.duration_ms / 1000.0)
        if isinstance(cmd, c.SetCPCmd):
            delta = cmd.mode == c.CPMode.RELATIVE
            r_deg = 0.0 if delta else start[3]  # CP carries no r: it keeps the current one
            goal = self._offset(start, (cmd.x_mm, cmd.y_mm, cmd.z_mm, r_deg), delta)
            path = self._checked([start, goal])
            speed = cmd.velocity_mm_s if cmd.velocity_mm_s > 0 else self._cp.junction_velocity_mm_s
            return self._timed(index, path, speed)
        if isinstance(cmd, c.SetHOMECmd):
            home = self._home
            goal = (home.x_mm, home.y_mm, home.z_mm, home.r_deg)
            return self._timed(index, self._checked(self._joint_path(start, goal)))
        if isinstance(cmd, c.SetPTPCmd):
            return self._timed(index, self._checked(self._ptp_path(start, cmd)))
        self._apply_setting(cmd)
        return None

    def _ptp_path(self, start: Joints, cmd: c.SetPTPCmd) -> list[Joints]:
        m, values = cmd.mode, (cmd.x_mm, cmd.y_mm, cmd.z_mm, cmd.r_deg)
        if m in c.ANGLE_PTP_MODES:
            goal = self.workspace.forward(*values)
        elif m == c.PTPMode.MOVJ_INC:
            here = self.workspace.inverse(*start)
            assert here is not None  # the current pose is always reachable
            goal = self.workspace.forward(*(a + b for a, b in zip(here, values, strict=True)))
        else:
            goal = self._offset(start, values, m in c.RELATIVE_PTP_MODES)
        if m in (c.PTPMode.MOVL_XYZ, c.PTPMode.MOVL_ANGLE, c.PTPMode.MOVL_INC):
            return [start, goal]
        if m not in (c.PTPMode.JUMP_XYZ, c.PTPMode.JUMP_ANGLE, c.PTPMode.JUMP_MOVL_XYZ):
            return self._joint_path(start, goal)
        high = max(start[2], goal[2])
        top = min(high + self._ptp_jump.jump_height_mm, max(self._ptp_jump.z_limit_mm, high))
        up, over = (*start[:2], top, start[3]), (*goal[:2], top, goal[3])
        middle = [up, over] if m == c.PTPMode.JUMP_MOVL_XYZ else self._joint_path(up, over)
        return [start, *middle, goal]

    @staticmethod
    def _offset(start: Joints, values: Joints, relative: bool) -> Joints:
        if relative:
            return tuple(a + b for a, b in zip(start, values, strict=True))  # type: ignore[return-value]
        return values

    def _joint_path(self, start: Joints, goal: Joints, steps: int = 16) -> list[Joints]:
        """Samples of a move interpolated in joint space (the arc a MOVJ really draws)."""
        a, b = self.workspace.inverse(*start), self.workspace.inverse(*goal)
        if a is None or b is None:
            return [start, goal]  # _checked refuses the unreachable end
        path = [start]
        for i in range(1, steps):
            t = i / steps
            path.append(
                self.workspace.forward(*(u + t * (v - u) for u, v in zip(a, b, strict=True)))
            )
        return [*path, goal]

    def _checked(self, path: list[Joints], step_mm: float = 5.0) -> list[Joints]:
        """Refuse the path (alarm) if any point along it, sampled every few mm, is unreachable."""
        for a, b in itertools.pairwise(path):
            n = max(1, math.ceil(math.dist(a[:3], b[:3]) / step_mm))
            for i in range(n + 1):
                p = [u + i / n * (v - u) for u, v in zip(a, b, strict=True)]
                found = self.workspace.violation(*p)
                if found is not None:
                    raise _PlanRefused(*found)
        return path

    def _timed(self, index: int, path: list[Joints], speed_mm_s: float | None = None) -> Motion:
        if speed_mm_s is None:
            ratio = self._ptp_common.velocity_ratio_pct / 100.0
            speed_mm_s = self._ptp_coord.xyz_velocity_mm_s * ratio
        motion = Motion(index, path, 0.0)
        motion.duration_s = motion.lengths[-1] / max(speed_mm_s, 1e-3)
        return motion

    # ---- transports ----------------------------------------------------------------------

    def serial(self, timeout: float | None = 0.01) -> EmulatedSerial:
        """A fresh in-memory serial-like port wired to this emulator."""
        return EmulatedSerial(self, timeout)

    def start(self) -> str:
        """Serve the protocol on a new pseudo-terminal; returns the path a client opens."""
        return self._pty.start()

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal."""
        self._pty.stop()

    def reconnect(self) -> str:
        """Plug the cable back in after a disconnect: forget the disconnect fault and serve a
        new pseudo-terminal (its path is returned). The queue, the pose and the drawing are
        kept, as they are on an arm that stayed powered while its USB link dropped."""
        with self._lock:
            self.disconnected = False
            self.faults = replace(self.faults, disconnect_after=None)
            self._decoder.clear()
        if self._pty.running:
            self._pty.stop()
            return self._pty.start()
        return ""

    def power_cycle(self) -> None:
        """Switch the arm off and on: the motion stops where it is (the pen stays put), the
        queue, its indices and the alarms are gone, and the link drops (call
        :meth:`reconnect`). The drawing on the paper stays."""
        with self._lock:
            self._advance()
            self._force_stop()
            self._queue.clear()
            self._alarms.clear()
            self._next_index, self._done_index = 1, 0
            self._running = True
            self.disconnected = True
            self.power_cycles += 1

    def __enter__(self) -> str:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- preview -------------------------------------------------------------------------

    def render_png(self, path: str | Path | None, **options: Any) -> np.ndarray:
        """The touch record drawn from above: see :func:`calli.robot.pen.render_touches`."""
        here = self.pose
        return render_touches(self.touches, (here.x_mm, here.y_mm, here.z_mm), path, **options)
