"""The Dobot codec and typed commands: golden frames, layouts, round trips and decoder fuzzing."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calli.errors import CorruptReply
from calli.robot import commands as c
from calli.robot.protocol import MAX_PARAMS, Frame, FrameDecoder, checksum, encode_frame


def hexbytes(text: str) -> bytes:
    return bytes.fromhex(text)


# ---- golden frames --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "queued", "wire"),
    [
        (c.GetPose(), False, "AA AA 02 0A 00 F6"),
        (c.SetQueuedCmdStartExec(), False, "AA AA 02 F0 01 0F"),
        (c.SetQueuedCmdClear(), False, "AA AA 02 F5 01 0A"),
        (c.GetAlarmsState(), False, "AA AA 02 14 00 EC"),
        (c.ClearAllAlarmsState(), False, "AA AA 02 14 01 EB"),
        (c.GetQueuedCmdLeftSpace(), False, "AA AA 02 F7 00 09"),
    ],
)
def test_golden_frames(command: c.Command, queued: bool, wire: str) -> None:
    assert command.request(queued=queued).encode() == hexbytes(wire)


def _check_layout(wire: bytes, cmd_id: int, mode: int, floats: tuple[float, ...]) -> None:
    assert len(wire) == 0x13 + 4
    assert wire[0:2] == b"\xaa\xaa"
    assert wire[2] == 0x13
    assert wire[3] == cmd_id
    assert wire[4] == 0x03  # rw | queued
    assert wire[5] == mode
    for i, value in enumerate(floats):
        assert wire[6 + 4 * i : 10 + 4 * i] == struct.pack("<f", value)
    assert (sum(wire[3:-1]) + wire[-1]) & 0xFF == 0


def test_ptp_frame_layout() -> None:
    cmd = c.SetPTPCmd(c.PTPMode.MOVL_XYZ, 200.0, -12.5, -4.0, 30.0)
    wire = cmd.request(queued=True).encode()
    _check_layout(wire, 84, 2, (200.0, -12.5, -4.0, 30.0))
    assert wire[:6] == hexbytes("AA AA 13 54 03 02")


def test_cp_frame_layout() -> None:
    cmd = c.SetCPCmd(c.CPMode.ABSOLUTE, 210.0, 15.0, -3.5, 40.0)
    wire = cmd.request(queued=True).encode()
    _check_layout(wire, 91, 1, (210.0, 15.0, -3.5, 40.0))
    assert wire[:6] == hexbytes("AA AA 13 5B 03 01")


def test_other_layouts() -> None:
    assert c.SetWAITCmd(500).params() == struct.pack("<I", 500)
    assert c.SetHOMECmd().request(queued=True).encode()[2:5] == hexbytes("06 1F 03")
    assert len(c.SetCPParams(1, 2, 3, True).params()) == 13
    assert c.SetCPParams(1, 2, 3, True).params()[-1] == 1
    assert len(c.SetPTPJointParams().params()) == 32
    assert c.SetPTPJumpParams(20, 100).params() == struct.pack("<2f", 20, 100)


def test_ctrl_bits() -> None:
    f = Frame(84, 0x03)
    assert f.rw and f.is_queued
    assert not Frame(10, 0x00).rw
    assert not c.GetPose().request().is_queued
    assert c.SetCPParams().request(queued=True).ctrl == 0x03
    with pytest.raises(ValueError):
        c.GetPose().request(queued=True)


def test_frame_limits() -> None:
    Frame(1, 1, bytes(MAX_PARAMS))
    with pytest.raises(ValueError):
        Frame(1, 1, bytes(MAX_PARAMS + 1))
    with pytest.raises(ValueError):
        Frame(256, 0)


def test_decoder_counts_bad_frames() -> None:
    good = encode_frame(10, 0)
    bad = bytearray(good)
    bad[-1] ^= 1
    too_long = b"\xaa\xaa\xaa"  # len 0xAA is impossible, the next AA AA starts the real frame
    d = FrameDecoder()
    frames = d.feed(bytes(bad) + b"junk" + too_long + good[2:] + b"\xaa\xaa\x01\x00\x00" + good)
    assert frames == [Frame(10, 0), Frame(10, 0)]
    assert d.bad_checksum == 1
    assert d.bad_length == 2
    assert d.pending == 0


def test_decoder_waits_for_the_rest() -> None:
    wire = encode_frame(84, 3, bytes(17))
    d = FrameDecoder()
    for b in wire[:-1]:
        assert d.feed(bytes([b])) == []
    assert d.feed(wire[-1:]) == [Frame(84, 3, bytes(17))]


# ---- typed commands ---------------------------------------------------------------------------


REQUESTS = [
    c.SetHOMEParams(200, 0, 50, 0),
    c.SetHOMECmd(),
    c.SetPTPJointParams((1, 2, 3, 4), (5, 6, 7, 8)),
    c.SetPTPCoordinateParams(100, 50, 80, 40),
    c.SetPTPJumpParams(25, 120),
    c.SetPTPCommonParams(50, 60),
    c.SetPTPCmd(c.PTPMode.JUMP_XYZ, 200, 10, -4, 0),
    c.SetCPParams(100, 80, 60, True),
    c.SetCPCmd(c.CPMode.RELATIVE, 1, -2, 0.5, 20),
    c.SetWAITCmd(250),
    c.GetPose(),
    c.GetAlarmsState(),
    c.ClearAllAlarmsState(),
    c.GetHOMEParams(),
    c.SetQueuedCmdStartExec(),
    c.SetQueuedCmdStopExec(),
    c.SetQueuedCmdForceStopExec(),
    c.SetQueuedCmdClear(),
    c.GetQueuedCmdCurrentIndex(),
    c.GetQueuedCmdLeftSpace(),
]


@pytest.mark.parametrize("command", REQUESTS, ids=lambda cmd: type(cmd).__name__)
def test_request_round_trip(command: c.Command) -> None:
    queued = command.QUEUEABLE
    frame = FrameDecoder().feed(command.request(queued=queued).encode())[0]
    assert frame.is_queued == queued
    assert c.parse_request(frame) == command


def test_reply_parsing() -> None:
    pose = c.Pose(200, 0, 50, 0, 0, 8, 34, 0)
    assert c.GetPose().parse_reply(Frame(10, 0, c.GetPose.pack_data(pose))) == pose
    mask = c.GetAlarmsState.pack_data({0x11, 0x00, 0x7F})
    assert len(mask) == 16 and mask[2] == 0x02
    assert c.GetAlarmsState().parse_reply(Frame(20, 0, mask)) == {0x11, 0x00, 0x7F}
    index = Frame(91, 3, struct.pack("<Q", 2**40 + 5))
    assert c.SetCPCmd().parse_reply(index, queued=True) == 2**40 + 5
    assert c.SetQueuedCmdClear().parse_reply(Frame(245, 1)) is None
    assert c.GetQueuedCmdLeftSpace().parse_reply(Frame(247, 0, struct.pack("<I", 9))) == 9
    with pytest.raises(CorruptReply):
        c.GetPose().parse_reply(Frame(10, 0, bytes(31)))
    with pytest.raises(CorruptReply):
        c.SetCPCmd().parse_reply(Frame(91, 3, bytes(4)), queued=True)


def test_idempotence() -> None:
    assert c.SetCPCmd(c.CPMode.ABSOLUTE).idempotent
    assert not c.SetCPCmd(c.CPMode.RELATIVE).idempotent
    assert not c.SetPTPCmd(c.PTPMode.MOVL_INC).idempotent
    assert c.SetPTPCmd(c.PTPMode.MOVJ_ANGLE).idempotent
    assert "0x11 (plan: out of workspace)" in c.describe_alarms({0x11})


# ---- round trips and fuzzing ------------------------------------------------------------------

frames = st.builds(
    Frame,
    id=st.integers(0, 255),
    ctrl=st.integers(0, 255),
    params=st.binary(max_size=MAX_PARAMS),
)
no_aa = st.binary(max_size=40).map(lambda b: b.replace(b"\xaa", b"\x55"))
no_aa_frames = st.builds(
    Frame,
    id=st.integers(0, 255).filter(lambda v: v != 0xAA),
    ctrl=st.integers(0, 255).filter(lambda v: v != 0xAA),
    params=no_aa,
)


def chunked(data: bytes, sizes: list[int]) -> list[bytes]:
    out, i = [], 0
    for size in sizes:
        out.append(data[i : i + size])
        i += size
    out.append(data[i:])
    return out


def decode_all(chunks: list[bytes]) -> tuple[list[Frame], FrameDecoder]:
    d = FrameDecoder()
    got = [f for chunk in chunks for f in d.feed(chunk)]
    return got, d


@given(frames)
def test_encode_decode_round_trip(frame: Frame) -> None:
    wire = frame.encode()
    assert wire[2] == 2 + len(frame.params) < 0xAA
    assert checksum(wire[3:-1]) == wire[-1]
    assert FrameDecoder().feed(wire) == [frame]


@settings(max_examples=150, deadline=None)
@given(st.lists(frames, max_size=8), st.lists(st.integers(0, 60), max_size=30))
def test_split_and_concatenated_frames_all_recovered(sent: list[Frame], sizes: list[int]) -> None:
    stream = b"".join(f.encode() for f in sent)
    got, d = decode_all(chunked(stream, sizes))
    assert got == sent
    assert d.dropped == 0 and d.pending == 0


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(no_aa, frames), max_size=6),
    no_aa,
    st.lists(st.integers(0, 60), max_size=30),
)
def test_frames_between_garbage_all_recovered(
    pieces: list[tuple[bytes, Frame]], tail: bytes, sizes: list[int]
) -> None:
    stream = b"".join(junk + f.encode() for junk, f in pieces) + tail
    got, _ = decode_all(chunked(stream, sizes))
    assert got == [f for _, f in pieces]


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(no_aa, no_aa_frames, st.booleans(), st.integers(1, 255)), max_size=6),
    st.lists(st.integers(0, 60), max_size=30),
)
def test_bad_checksums_dropped_and_counted(
    pieces: list[tuple[bytes, Frame, bool, int]], sizes: list[int]
) -> None:
    stream = bytearray()
    for junk, frame, corrupt, flip in pieces:
        wire = bytearray(frame.encode())
        if corrupt:
            wire[-1] ^= flip
        stream += junk + wire
    got, d = decode_all(chunked(bytes(stream), sizes))
    assert got == [f for _, f, corrupt, _ in pieces if not corrupt]
    assert d.bad_checksum == sum(corrupt for _, _, corrupt, _ in pieces)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.one_of(st.binary(max_size=50), frames.map(Frame.encode)), max_size=10),
    st.lists(st.integers(0, 80), max_size=30),
)
def test_arbitrary_bytes_never_crash_or_misframe(parts: list[bytes], sizes: list[int]) -> None:
    stream = b"".join(parts)
    got, d = decode_all(chunked(stream, sizes))
    # Never mis-framed: every decoded frame is a checksum-valid run of the stream itself.
    for frame in got:
        assert frame.encode() in stream
    assert d.pending <= 3 + 0xA9 + 1
