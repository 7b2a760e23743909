"""A Dobot Magician that lives in software, so the client, the writer and their tests need no arm.

The core is sans-IO (:meth:`DobotEmulator.handle_bytes`: request bytes in, reply chunks out) and
sits behind two transports: an in-memory serial-like object for fast unit tests and a real
pseudo-terminal served from a thread, which pyserial opens like a USB port. It keeps a motion
queue with increasing uint64 indices, refuses targets outside :class:`Workspace` with alarm 0x11,
records where the pen touched the paper and renders that record to a PNG (line widths from z
through a callable, so a pressed brush draws wide). Faults can be injected (:class:`Faults`) to
exercise every error path of the client, and :meth:`DobotEmulator.reconnect` plugs the cable
back in after a disconnect, keeping the queue and the drawing. The arm's geometry lives in
:mod:`calli.robot.workspace` and is re-exported here.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import math
import os
import select
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import astuple, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calli.errors import CorruptReply
from calli.robot import commands as c
from calli.robot.protocol import Frame, FrameDecoder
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


class _PenRecorder:
    """Turns the pen tip's path into polylines of the parts at or below the paper height."""

    def __init__(self, paper_z_mm: float, start: Point) -> None:
        self.paper_z_mm = paper_z_mm
        self.strokes: list[list[Point]] = []
        self._last = start
        if start[2] <= paper_z_mm:
            self.strokes.append([start])

    def move(self, p: Point) -> None:
        a, pz = self._last, self.paper_z_mm
        if p == a:
            return
        down_a, down_b = a[2] <= pz, p[2] <= pz
        if down_a != down_b:
            t = (pz - a[2]) / (p[2] - a[2])
            crossing = (a[0] + t * (p[0] - a[0]), a[1] + t * (p[1] - a[1]), pz)
            if down_a:
                self.strokes[-1].append(crossing)
            else:
                self.strokes.append([crossing, p])
        elif down_a:
            self.strokes[-1].append(p)
        self._last = p


@dataclass
class _Motion:
    """One queued command being executed: its path (x, y, z, r) and how long it takes."""

    index: int
    path: list[Joints]
    duration_s: float
    start_s: float = 0.0
    lengths: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        total, self.lengths = 0.0, [0.0]
        for a, b in itertools.pairwise(self.path):
            total += math.dist(a[:3], b[:3])
            self.lengths.append(total)

    def split(self, fraction: float) -> list[Joints]:
        """The path travelled up to ``fraction`` of the length, ending at the exact spot."""
        if len(self.path) < 2 or self.lengths[-1] == 0.0:
            return self.path[:1]
        goal = fraction * self.lengths[-1]
        out = [self.path[0]]
        for i in range(1, len(self.path)):
            if self.lengths[i] >= goal:
                a, b = self.path[i - 1], self.path[i]
                span = self.lengths[i] - self.lengths[i - 1]
                t = 0.0 if span == 0 else (goal - self.lengths[i - 1]) / span
                out.append(tuple(u + t * (v - u) for u, v in zip(a, b, strict=True)))  # type: ignore[arg-type]
                return out
            out.append(self.path[i])
        return out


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
    ) -> None:
        if time_scale is not None and time_scale <= 0:
            raise ValueError("time_scale must be positive or None")
        self.workspace, self.paper_z_mm, self.time_scale = workspace, paper_z_mm, time_scale
        self.queue_capacity, self.baud, self.faults = queue_capacity, baud, faults
        self._lock = threading.RLock()
        self._decoder = FrameDecoder()
        self._home = home
        self._pose: Joints = (home.x_mm, home.y_mm, home.z_mm, home.r_deg)
        self._pen = _PenRecorder(paper_z_mm, self._pose[:3])
        self._alarms: set[int] = set()
        self._queue: deque[tuple[int, c.Command, float]] = deque()
        self._current: _Motion | None = None
        self._running = True
        self._free_at = 0.0
        self._next_index = 1
        self._done_index = 0
        self._ptp_coord = c.SetPTPCoordinateParams()
        self._ptp_common = c.SetPTPCommonParams()
        self._ptp_jump = c.SetPTPJumpParams()
        self._cp = c.SetCPParams()
        self.commands_received = 0
        self.overflows = 0
        self.ignored = 0
        self.disconnected = False
        self.last_alarm_reason = ""
        self._thread: threading.Thread | None = None
        self._fds: dict[str, int] = {}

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

    def _pen_travel_from_start(self, motion: _Motion, fraction: float) -> None:
        self._pose = motion.path[0]
        self._travel(motion.split(fraction)[1:])

    def _travel(self, points: list[Joints]) -> None:
        for p in points:
            self._pen.move(p[:3])
        if points:
            self._pose = points[-1]

    def _plan(self, index: int, cmd: c.Command) -> _Motion | None:
        """The motion a queued command makes, or None for one that does not move."""
        start = self._pose
        if isinstance(cmd, c.SetWAITCmd):
            return _Motion(index, [start], cmd.duration_ms / 1000.0)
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

    def _timed(self, index: int, path: list[Joints], speed_mm_s: float | None = None) -> _Motion:
        if speed_mm_s is None:
            ratio = self._ptp_common.velocity_ratio_pct / 100.0
            speed_mm_s = self._ptp_coord.xyz_velocity_mm_s * ratio
        motion = _Motion(index, path, 0.0)
        motion.duration_s = motion.lengths[-1] / max(speed_mm_s, 1e-3)
        return motion

    # ---- transports ----------------------------------------------------------------------

    def serial(self, timeout: float | None = 0.01) -> EmulatedSerial:
        """A fresh in-memory serial-like port wired to this emulator."""
        return EmulatedSerial(self, timeout)

    def start(self) -> str:
        """Serve the protocol on a new pseudo-terminal; returns the path a client opens."""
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

    def reconnect(self) -> str:
        """Plug the cable back in after a disconnect: forget the disconnect fault and serve a
        new pseudo-terminal (its path is returned). The queue, the pose and the drawing are
        kept, as they are on an arm that stayed powered while its USB link dropped."""
        with self._lock:
            self.disconnected = False
            self.faults = replace(self.faults, disconnect_after=None)
            self._decoder.clear()
        self.stop()
        return self.start()

    def _close(self, name: str) -> None:
        fd = self._fds.pop(name, None)
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> str:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _serve(self) -> None:
        master, wake_r = self._fds["master"], self._fds["wake_r"]
        while True:
            ready, _, _ = select.select([master, wake_r], [], [], 0.5)
            if wake_r in ready:
                return
            if master not in ready:
                continue
            if self.disconnected:
                # The request after the last answered one: vanish like a pulled cable, so the
                # client's read fails. Closing both ends any earlier could lose the last reply.
                self._close("master")
                self._close("slave")
                return
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            chunks = self.handle_bytes(data)
            if self.baud:
                time.sleep((len(data) + sum(map(len, chunks))) * 10 / self.baud)
            try:
                for chunk in chunks:
                    os.write(master, chunk)
            except OSError:
                return

    # ---- preview -------------------------------------------------------------------------

    def render_png(
        self,
        path: str | Path | None,
        *,
        px_per_mm: float = 4.0,
        pen_width_mm: float = 0.5,
        margin_mm: float = 5.0,
        bounds_mm: tuple[float, float, float, float] | None = None,
        width_mm: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> np.ndarray:
        """Draw the touch record, seen from above with the robot below the picture (+x points
        up the image, +y to the left), black on white. ``bounds_mm`` is (x_min, y_min, x_max,
        y_max); by default the drawing's extent plus ``margin_mm``. ``width_mm`` maps an array
        of pen z (mm) to line widths (mm), e.g. the inverse of a calibration's width→z map, so a
        pressed brush shows as a wide line; without it every line is ``pen_width_mm`` wide.
        Writes a PNG when ``path`` is given; returns the uint8 image (0 = ink)."""
        import numpy as np

        strokes = self.touches
        if bounds_mm is None:
            here = self.pose
            pts = [p for s in strokes for p in s] or [(here.x_mm, here.y_mm, here.z_mm)]
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            bounds_mm = (min(xs) - margin_mm, min(ys) - margin_mm)
            bounds_mm += (max(xs) + margin_mm, max(ys) + margin_mm)
        x_min, y_min, x_max, y_max = bounds_mm
        height = max(1, math.ceil((x_max - x_min) * px_per_mm))
        width = max(1, math.ceil((y_max - y_min) * px_per_mm))
        lines, widths = [], []
        for stroke in strokes:
            xyz = np.asarray(stroke, dtype=float).reshape(-1, 3)
            # Column from y, row from x; pixel centres at integers, as calli.render draws.
            cols = (y_max - xyz[:, 1]) * px_per_mm
            rows = (x_max - xyz[:, 0]) * px_per_mm
            lines.append(np.column_stack([cols, rows]))
            w = pen_width_mm if width_mm is None else width_mm(xyz[:, 2])
            widths.append(np.broadcast_to(np.asarray(w, dtype=float), len(xyz)) * px_per_mm)
        coverage = stamp_discs((height, width), lines, widths)
        image = np.round(255.0 * (1.0 - coverage)).astype(np.uint8)
        if path is not None:
            Path(path).write_bytes(png_bytes(image, str(path)))
        return image


def stamp_discs(
    shape_hw: tuple[int, int],
    polylines_px: Sequence[np.ndarray],
    widths_px: Sequence[np.ndarray],
    supersample: int = 4,
) -> np.ndarray:
    """Ink coverage in [0, 1] (H, W) of variable-width lines: discs of the local width every
    quarter pixel along each polyline (N, 2: column, row; pixel centres at integers), drawn on a
    supersampled canvas and box-filtered, the way :func:`calli.render.ink` draws strokes, so the
    two can be compared pixel for pixel."""
    import cv2
    import numpy as np

    ss, one = max(1, int(supersample)), 16  # cv2 takes 4 fractional bits
    h, w = shape_hw
    big = np.zeros((h * ss, w * ss), np.uint8)
    for xy, wd in zip(polylines_px, widths_px, strict=True):
        xy, wd = np.asarray(xy, float).reshape(-1, 2), np.asarray(wd, float).reshape(-1)
        if len(xy) > 1:
            seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
            along = np.concatenate([[0.0], np.cumsum(seg)])
            t = np.linspace(0.0, along[-1], max(2, int(np.ceil(along[-1] * 4)) + 1))
            xy = np.column_stack([np.interp(t, along, xy[:, 0]), np.interp(t, along, xy[:, 1])])
            wd = np.interp(t, along, wd)
        for (x, y), d in zip((xy + 0.5) * ss - 0.5, wd * ss, strict=True):
            radius = max(d / 2.0, 0.5 * ss)
            centre = (round(x * one), round(y * one))
            cv2.circle(big, centre, round(radius * one), 255, -1, cv2.LINE_8, 4)
    if ss > 1:
        big = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    return big.astype(np.float32) / 255.0


def png_bytes(image: np.ndarray, name: str = "image") -> bytes:
    """PNG encoding of a uint8 image."""
    import cv2

    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {name} as PNG")
    return png.tobytes()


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
