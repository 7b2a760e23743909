"""Typed Dobot Magician commands: ids, ctrl bits and packed little-endian layouts.

Each command is a frozen dataclass that builds its request :class:`Frame` and parses the reply.
The same classes decode requests (:func:`parse_request`) and pack get-replies
(:meth:`Command.pack_data`), so the emulator and the client cannot drift apart. Layouts follow
``DobotType.h`` of the V1.1.5 protocol (``#pragma pack(1)``, IEEE-754 float32).
"""

from __future__ import annotations

import struct
from dataclasses import astuple, dataclass
from enum import IntEnum
from typing import Any, ClassVar

from calli.errors import CorruptReply
from calli.robot.protocol import CTRL_QUEUED, CTRL_RW, Frame


class PTPMode(IntEnum):
    """Point-to-point motion modes of SetPTPCmd (84)."""

    JUMP_XYZ = 0
    MOVJ_XYZ = 1
    MOVL_XYZ = 2
    JUMP_ANGLE = 3
    MOVJ_ANGLE = 4
    MOVL_ANGLE = 5
    MOVJ_INC = 6
    MOVL_INC = 7
    MOVJ_XYZ_INC = 8
    JUMP_MOVL_XYZ = 9


#: PTP modes whose target is relative to the current pose: re-sending one moves twice.
RELATIVE_PTP_MODES = frozenset({PTPMode.MOVJ_INC, PTPMode.MOVL_INC, PTPMode.MOVJ_XYZ_INC})
#: PTP modes whose four values are joint angles j1..j4 in degrees, not x, y, z, r.
ANGLE_PTP_MODES = frozenset({PTPMode.JUMP_ANGLE, PTPMode.MOVJ_ANGLE, PTPMode.MOVL_ANGLE})


class CPMode(IntEnum):
    """Continuous-path modes of SetCPCmd (91)."""

    RELATIVE = 0
    ABSOLUTE = 1


#: Alarm bits as listed by magician_ros2; unverified against the official ALARM Description.
ALARM_NAMES: dict[int, str] = {
    0x10: "plan: pose abnormal",
    0x11: "plan: out of workspace",
    0x12: "plan: joint limit",
    0x21: "motion: out of workspace",
    **dict.fromkeys(range(0x30, 0x34), "overspeed"),
    **dict.fromkeys(range(0x40, 0x48), "axis limit"),
    **dict.fromkeys(range(0x50, 0x54), "lost steps"),
}


def describe_alarms(codes: frozenset[int] | set[int]) -> str:
    """One line such as ``0x11 (plan: out of workspace)`` for error messages."""
    return ", ".join(f"0x{c:02X} ({ALARM_NAMES.get(c, 'unknown')})" for c in sorted(codes))


def _unpack(fmt: str, params: bytes, what: str) -> tuple[Any, ...]:
    """``struct.unpack`` that reports a short or long reply as :class:`CorruptReply`."""
    size = struct.calcsize(fmt)
    if len(params) != size:
        raise CorruptReply(f"{what}: expected {size} param bytes, got {len(params)}")
    return struct.unpack(fmt, params)


@dataclass(frozen=True)
class Command:
    """Base of every command. Subclasses set ``ID``, ``WRITE`` and the packed ``FMT``.

    ``FMT`` describes the request params (for sets) and is applied to the dataclass fields in
    order; ``REPLY_FMT`` describes the data a get returns. ``IDEMPOTENT`` says whether sending
    the command twice is harmless, which decides whether the client may re-send it queued.
    """

    ID: ClassVar[int]
    WRITE: ClassVar[bool] = True
    QUEUEABLE: ClassVar[bool] = False
    FMT: ClassVar[str] = "<"
    REPLY_FMT: ClassVar[str | None] = None
    REPLY_TYPE: ClassVar[type | None] = None  # a record built from the reply's values, or int

    @property
    def idempotent(self) -> bool:
        """True when a duplicate copy in the robot's queue does no harm."""
        return True

    def params(self) -> bytes:
        """The packed request params."""
        return struct.pack(self.FMT, *astuple(self))

    @classmethod
    def from_params(cls, params: bytes) -> Command:
        """Rebuild a request from its params (used by the emulator)."""
        return cls(*_unpack(cls.FMT, params, cls.__name__))

    def request(self, *, queued: bool = False) -> Frame:
        """The request frame; ``queued`` puts a queueable command in the motion queue."""
        if queued and not self.QUEUEABLE:
            raise ValueError(f"{type(self).__name__} cannot be queued")
        ctrl = (CTRL_RW if self.WRITE else 0) | (CTRL_QUEUED if queued else 0)
        return Frame(self.ID, ctrl, self.params())

    def parse_reply(self, frame: Frame, *, queued: bool = False) -> Any:
        """The value a reply carries: the uint64 queue index for a queued command, the decoded
        data for a get, None for an immediate set. Raises :class:`CorruptReply` on a bad layout.
        """
        if queued:
            return _unpack("<Q", frame.params, f"{type(self).__name__} queue index")[0]
        if self.REPLY_FMT is None:
            return None  # immediate sets echo with empty params; extra bytes are harmless
        return self.parse_data(frame.params)

    @classmethod
    def parse_data(cls, params: bytes) -> Any:
        """Decode the data of a get-reply: a ``REPLY_TYPE`` record, an int, or the raw tuple."""
        values = _unpack(cls.REPLY_FMT or "<", params, cls.__name__)
        if cls.REPLY_TYPE is int:
            return values[0]
        return cls.REPLY_TYPE(*values) if cls.REPLY_TYPE is not None else values

    @classmethod
    def pack_data(cls, value: Any) -> bytes:
        """Encode the data of a get-reply (the inverse of :meth:`parse_data`)."""
        if cls.REPLY_TYPE is int:
            value = (value,)
        elif cls.REPLY_TYPE is not None:
            value = astuple(value)
        return struct.pack(cls.REPLY_FMT or "<", *value)


@dataclass(frozen=True)
class Pose:
    """Where the arm is: Cartesian tool pose and the four joint angles."""

    x_mm: float
    y_mm: float
    z_mm: float
    r_deg: float
    j1_deg: float
    j2_deg: float
    j3_deg: float
    j4_deg: float


@dataclass(frozen=True)
class GetPose(Command):
    """Read the current pose (10)."""

    ID: ClassVar[int] = 10
    WRITE: ClassVar[bool] = False
    REPLY_FMT: ClassVar[str] = "<8f"
    REPLY_TYPE: ClassVar[type] = Pose


@dataclass(frozen=True)
class GetAlarmsState(Command):
    """Read the alarm bitmask (20, read): bit ``code`` lives in byte ``code // 8``."""

    ID: ClassVar[int] = 20
    WRITE: ClassVar[bool] = False
    REPLY_FMT: ClassVar[str] = "<16s"
    SIZE: ClassVar[int] = 16

    @classmethod
    def parse_data(cls, params: bytes) -> frozenset[int]:
        # Any length is accepted: a longer mask from newer firmware only adds codes.
        return frozenset(
            8 * i + bit for i, byte in enumerate(params) for bit in range(8) if byte >> bit & 1
        )

    @classmethod
    def pack_data(cls, value: frozenset[int] | set[int]) -> bytes:
        mask = bytearray(cls.SIZE)
        for code in value:
            mask[code // 8] |= 1 << (code % 8)
        return bytes(mask)


@dataclass(frozen=True)
class ClearAllAlarmsState(Command):
    """Clear every alarm (20, write): same id as the get, the rw bit tells them apart."""

    ID: ClassVar[int] = 20


@dataclass(frozen=True)
class HomeParams:
    """Where SetHOMECmd sends the arm."""

    x_mm: float
    y_mm: float
    z_mm: float
    r_deg: float


@dataclass(frozen=True)
class SetHOMEParams(Command):
    """Set the homing target (30, write)."""

    ID: ClassVar[int] = 30
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<4f"
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    r_deg: float = 0.0


@dataclass(frozen=True)
class GetHOMEParams(Command):
    """Read the homing target (30, read)."""

    ID: ClassVar[int] = 30
    WRITE: ClassVar[bool] = False
    REPLY_FMT: ClassVar[str] = "<4f"
    REPLY_TYPE: ClassVar[type] = HomeParams


@dataclass(frozen=True)
class SetHOMECmd(Command):
    """Home the arm (31); the base encoder is incremental, so this must come first."""

    ID: ClassVar[int] = 31
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<I"
    reserved: int = 0


def _four(values: tuple[float, ...]) -> tuple[float, float, float, float]:
    if len(values) != 4:
        raise ValueError(f"expected one value per joint (4), got {len(values)}")
    return tuple(float(v) for v in values)  # type: ignore[return-value]


@dataclass(frozen=True)
class SetPTPJointParams(Command):
    """Per-joint PTP velocity (deg/s) and acceleration (deg/s^2) (80)."""

    ID: ClassVar[int] = 80
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<8f"
    velocity_deg_s: tuple[float, float, float, float] = (200.0,) * 4
    acceleration_deg_s2: tuple[float, float, float, float] = (200.0,) * 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity_deg_s", _four(self.velocity_deg_s))
        object.__setattr__(self, "acceleration_deg_s2", _four(self.acceleration_deg_s2))

    def params(self) -> bytes:
        return struct.pack(self.FMT, *self.velocity_deg_s, *self.acceleration_deg_s2)

    @classmethod
    def from_params(cls, params: bytes) -> SetPTPJointParams:
        v = _unpack(cls.FMT, params, cls.__name__)
        return cls(v[:4], v[4:])


@dataclass(frozen=True)
class SetPTPCoordinateParams(Command):
    """Cartesian PTP velocity and acceleration (81)."""

    ID: ClassVar[int] = 81
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<4f"
    xyz_velocity_mm_s: float = 200.0
    r_velocity_deg_s: float = 200.0
    xyz_acceleration_mm_s2: float = 200.0
    r_acceleration_deg_s2: float = 200.0


@dataclass(frozen=True)
class SetPTPJumpParams(Command):
    """How high a JUMP move lifts, and the z it never exceeds (82)."""

    ID: ClassVar[int] = 82
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<2f"
    jump_height_mm: float = 20.0
    z_limit_mm: float = 150.0


@dataclass(frozen=True)
class SetPTPCommonParams(Command):
    """Global PTP velocity and acceleration ratios in percent (83)."""

    ID: ClassVar[int] = 83
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<2f"
    velocity_ratio_pct: float = 100.0
    acceleration_ratio_pct: float = 100.0


@dataclass(frozen=True)
class SetPTPCmd(Command):
    """A point-to-point move (84). In the *_ANGLE modes the four values are j1..j4 in degrees;
    in the *_INC modes they are increments."""

    ID: ClassVar[int] = 84
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<B4f"
    mode: PTPMode = PTPMode.MOVL_XYZ
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    r_deg: float = 0.0

    @property
    def idempotent(self) -> bool:
        return self.mode not in RELATIVE_PTP_MODES

    @classmethod
    def from_params(cls, params: bytes) -> SetPTPCmd:
        mode, *rest = _unpack(cls.FMT, params, cls.__name__)
        return cls(PTPMode(mode), *rest)


@dataclass(frozen=True)
class SetCPParams(Command):
    """Continuous-path planner settings (90)."""

    ID: ClassVar[int] = 90
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<3f?"
    plan_acceleration_mm_s2: float = 100.0
    junction_velocity_mm_s: float = 100.0
    #: acceleration (mm/s^2) when ``real_time_track`` is off, otherwise the period (ms).
    acceleration_or_period: float = 100.0
    real_time_track: bool = False


@dataclass(frozen=True)
class SetCPCmd(Command):
    """One continuous-path point (91): segments blend, which is what drawing needs."""

    ID: ClassVar[int] = 91
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<B4f"
    mode: CPMode = CPMode.ABSOLUTE
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    velocity_mm_s: float = 0.0

    @property
    def idempotent(self) -> bool:
        return self.mode == CPMode.ABSOLUTE

    @classmethod
    def from_params(cls, params: bytes) -> SetCPCmd:
        mode, *rest = _unpack(cls.FMT, params, cls.__name__)
        return cls(CPMode(mode), *rest)


@dataclass(frozen=True)
class SetWAITCmd(Command):
    """Pause the queue for ``duration_ms`` (110)."""

    ID: ClassVar[int] = 110
    QUEUEABLE: ClassVar[bool] = True
    FMT: ClassVar[str] = "<I"
    duration_ms: int = 0


@dataclass(frozen=True)
class SetQueuedCmdStartExec(Command):
    """Run the motion queue (240). Always immediate: an alarm pauses the queue."""

    ID: ClassVar[int] = 240


@dataclass(frozen=True)
class SetQueuedCmdStopExec(Command):
    """Pause the queue after the current command (241)."""

    ID: ClassVar[int] = 241


@dataclass(frozen=True)
class SetQueuedCmdForceStopExec(Command):
    """Emergency stop: halt the current motion now and pause the queue (242)."""

    ID: ClassVar[int] = 242


@dataclass(frozen=True)
class SetQueuedCmdClear(Command):
    """Discard every queued command (245)."""

    ID: ClassVar[int] = 245


@dataclass(frozen=True)
class GetQueuedCmdCurrentIndex(Command):
    """The queue index the robot has reached (246, uint64)."""

    ID: ClassVar[int] = 246
    WRITE: ClassVar[bool] = False
    REPLY_FMT: ClassVar[str] = "<Q"
    REPLY_TYPE: ClassVar[type] = int


@dataclass(frozen=True)
class GetQueuedCmdLeftSpace(Command):
    """Free slots in the motion queue (247, uint32); the flow-control signal."""

    ID: ClassVar[int] = 247
    WRITE: ClassVar[bool] = False
    REPLY_FMT: ClassVar[str] = "<I"
    REPLY_TYPE: ClassVar[type] = int


COMMANDS: tuple[type[Command], ...] = (
    GetPose,
    GetAlarmsState,
    ClearAllAlarmsState,
    SetHOMEParams,
    GetHOMEParams,
    SetHOMECmd,
    SetPTPJointParams,
    SetPTPCoordinateParams,
    SetPTPJumpParams,
    SetPTPCommonParams,
    SetPTPCmd,
    SetCPParams,
    SetCPCmd,
    SetWAITCmd,
    SetQueuedCmdStartExec,
    SetQueuedCmdStopExec,
    SetQueuedCmdForceStopExec,
    SetQueuedCmdClear,
    GetQueuedCmdCurrentIndex,
    GetQueuedCmdLeftSpace,
)
_BY_KEY: dict[tuple[int, bool], type[Command]] = {(c.ID, c.WRITE): c for c in COMMANDS}


def command_class(frame: Frame) -> type[Command] | None:
    """The command class a request frame belongs to, by id and rw bit; None if unknown."""
    return _BY_KEY.get((frame.id, frame.rw))


def parse_request(frame: Frame) -> Command | None:
    """Decode a request frame into its command; None for an unknown id.

    Raises :class:`CorruptReply` when a known command has the wrong param layout and
    ``ValueError`` for an out-of-range enum value.
    """
    cls = command_class(frame)
    if cls is None:
        return None
    if cls.WRITE:
        return cls.from_params(frame.params)
    return cls()
