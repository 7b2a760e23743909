"""The emulated Magician: workspace, queue semantics, faults, touch record and PNG preview."""

from __future__ import annotations

import itertools
import math
import struct

import numpy as np
import pytest
from PIL import Image

from calli.robot import commands as c
from calli.robot.emulator import MAGICIAN, DobotEmulator, Faults, Workspace
from calli.robot.protocol import Frame, FrameDecoder


def talk(emu: DobotEmulator, command: c.Command, queued: bool = False) -> list[Frame]:
    """Send one request straight into the sans-IO core and decode what comes back."""
    chunks = emu.handle_bytes(command.request(queued=queued).encode())
    return FrameDecoder().feed(b"".join(chunks))


def ask(emu: DobotEmulator, command: c.Command, queued: bool = False):
    (reply,) = talk(emu, command, queued)
    return command.parse_reply(reply, queued=queued)


# ---- workspace --------------------------------------------------------------------------------


def test_workspace_reasons() -> None:
    assert MAGICIAN.check(200, 0, -4) is None
    assert "radius" in MAGICIAN.check(50, 0, 0)
    assert "radius" in MAGICIAN.check(300, 200, 0)
    assert "z" in MAGICIAN.check(200, 0, -120)
    assert "J3" in MAGICIAN.check(130, 0, -4)
    assert "J1" in MAGICIAN.check(-200, 10, 0)
    assert "J4" in MAGICIAN.check(200, 0, 0, r_deg=170)
    assert MAGICIAN.check(200, 0, 0) is None  # J4 unchecked without r
    narrow = Workspace(radius_max_mm=250)
    assert narrow.check(260, 0, 0) is not None


@pytest.mark.parametrize("point", [(200, 0, -4, 0), (250, 60, 20, 10), (180, -90, 40, -30)])
def test_forward_inverts_inverse(point: tuple[float, float, float, float]) -> None:
    joints = MAGICIAN.inverse(*point)
    assert joints is not None
    assert np.allclose(MAGICIAN.forward(*joints), point, atol=1e-6)


# ---- protocol behaviour -----------------------------------------------------------------------


def test_replies_echo_id_and_ctrl() -> None:
    emu = DobotEmulator()
    (reply,) = talk(emu, c.SetQueuedCmdStartExec())
    assert (reply.id, reply.ctrl, reply.params) == (240, 1, b"")
    pose = ask(emu, c.GetPose())
    assert (pose.x_mm, pose.y_mm, pose.z_mm) == (200, 0, 50)
    assert MAGICIAN.forward(pose.j1_deg, pose.j2_deg, pose.j3_deg, pose.j4_deg)[0] == pytest.approx(
        200, abs=1e-3
    )


def test_bad_checksum_is_silently_dropped() -> None:
    emu = DobotEmulator()
    wire = bytearray(c.GetPose().request().encode())
    wire[-1] ^= 0x40
    assert emu.handle_bytes(bytes(wire)) == []
    assert emu.bad_frames == 1 and emu.commands_received == 0


def test_queue_indices_increase_and_queue_executes() -> None:
    emu = DobotEmulator()
    first = ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 210, 0, 10, 50), queued=True)
    second = ask(emu, c.SetCPCmd(c.CPMode.RELATIVE, 0, 10, 0, 50), queued=True)
    assert (first, second) == (1, 2)
    assert ask(emu, c.GetQueuedCmdCurrentIndex()) == 2
    assert emu.pose.x_mm == 210 and emu.pose.y_mm == 10


def test_cp_keeps_the_tool_angle() -> None:
    emu = DobotEmulator()
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVJ_XYZ, 210, 0, 10, 30), queued=True)
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 220, 0, 10, 50), queued=True)
    assert emu.pose.r_deg == 30 and emu.alarms == frozenset()


def test_stop_clear_and_left_space() -> None:
    emu = DobotEmulator(queue_capacity=3)
    talk(emu, c.SetQueuedCmdStopExec())
    for _ in range(3):
        ask(emu, c.SetWAITCmd(1), queued=True)
    assert ask(emu, c.GetQueuedCmdLeftSpace()) == 0
    assert talk(emu, c.SetWAITCmd(1), queued=True) == []  # full: dropped
    assert emu.overflows == 1
    talk(emu, c.SetQueuedCmdClear())
    assert ask(emu, c.GetQueuedCmdLeftSpace()) == 3
    assert ask(emu, c.SetWAITCmd(1), queued=True) == 4  # indices keep counting
    talk(emu, c.SetQueuedCmdStartExec())
    assert emu.current_index == 4


def test_out_of_workspace_raises_alarm_and_pauses() -> None:
    emu = DobotEmulator()
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVL_XYZ, 400, 0, 0, 0), queued=True)
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVL_XYZ, 220, 0, 0, 0), queued=True)
    assert ask(emu, c.GetAlarmsState()) == {0x11}
    assert emu.current_index == 0 and emu.pose.x_mm == 200
    talk(emu, c.ClearAllAlarmsState())
    assert ask(emu, c.GetAlarmsState()) == frozenset()
    talk(emu, c.SetQueuedCmdStartExec())
    assert emu.current_index == 2 and emu.pose.x_mm == 220


def test_straight_line_is_checked_along_its_length() -> None:
    # Both ends are reachable, the middle of the line is too close to the base for J3.
    assert MAGICIAN.check(150, 150, 0) is None and MAGICIAN.check(150, -150, 0) is None
    assert MAGICIAN.check(150, 0, 0) is not None
    emu = DobotEmulator()
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVJ_XYZ, 150, 150, 0, 0), queued=True)
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVL_XYZ, 150, -150, 0, 0), queued=True)
    assert emu.alarms and emu.current_index == 1
    assert emu.pose.y_mm == pytest.approx(150)


def test_home_and_ptp_modes() -> None:
    emu = DobotEmulator()
    talk(emu, c.SetHOMEParams(230, 20, 30, 5))
    ask(emu, c.SetHOMECmd(), queued=True)
    assert (emu.pose.x_mm, emu.pose.y_mm, emu.pose.z_mm) == pytest.approx((230, 20, 30))
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVL_INC, -10, 0, 5, 0), queued=True)
    assert emu.pose.x_mm == pytest.approx(220) and emu.pose.z_mm == pytest.approx(35)
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVJ_ANGLE, 0, 20, 30, 0), queued=True)
    pose = emu.pose
    assert (pose.j1_deg, pose.j2_deg, pose.j3_deg) == pytest.approx((0, 20, 30), abs=1e-3)
    assert emu.alarms == frozenset()


def test_timed_mode_runs_at_simulated_speed() -> None:
    emu = DobotEmulator(time_scale=1e-3)  # 1000x slower than real: nothing finishes by itself
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 250, 0, 50, 50), queued=True)
    assert ask(emu, c.GetQueuedCmdCurrentIndex()) == 0
    assert 200 <= emu.pose.x_mm < 250
    emu.finish()
    assert emu.current_index == 1 and emu.pose.x_mm == 250


def test_force_stop_halts_mid_motion() -> None:
    emu = DobotEmulator(time_scale=1e-3, paper_z_mm=0)
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 200, 0, -4, 50), queued=True)
    emu.finish()
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 260, 0, -4, 50), queued=True)
    talk(emu, c.SetQueuedCmdForceStopExec())
    emu.finish()  # paused: nothing more happens
    assert emu.current_index == 2
    assert emu.pose.x_mm < 260
    assert emu.touches[-1][-1][0] < 260


# ---- faults -----------------------------------------------------------------------------------


def test_fault_injection() -> None:
    emu = DobotEmulator(faults=Faults(drop_reply={1}, corrupt_reply={2}, alarm_on={3}))
    assert emu.handle_bytes(c.GetPose().request().encode()) == []
    corrupt = b"".join(emu.handle_bytes(c.GetPose().request().encode()))
    assert len(corrupt) == 4 + 0x22 and FrameDecoder().feed(corrupt) == []
    assert ask(emu, c.GetAlarmsState()) == {0x10}
    emu.set_faults(Faults(split_replies=True, disconnect_after=5))
    chunks = emu.handle_bytes(c.GetPose().request().encode())
    assert all(len(chunk) == 1 for chunk in chunks) and len(chunks) == 4 + 0x22
    assert talk(emu, c.GetPose()) != []  # the 5th is answered ...
    assert emu.disconnected and emu.handle_bytes(c.GetPose().request().encode()) == []


def test_dropped_request_is_not_executed() -> None:
    emu = DobotEmulator(faults=Faults(drop_request={1}))
    assert talk(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 210, 0, 0, 10), queued=True) == []
    assert emu.current_index == 0 and emu.pose.x_mm == 200


def test_in_memory_port_keeps_chunks_apart() -> None:
    emu = DobotEmulator(faults=Faults(split_replies=True))
    port = emu.serial(timeout=0)
    port.write(c.GetQueuedCmdLeftSpace().request().encode())
    assert port.in_waiting == 1
    got = [port.read(100) for _ in range(10)]
    assert all(len(b) == 1 for b in got) and port.read(1) == b""
    assert struct.unpack("<I", b"".join(got)[5:9])[0] == 64


# ---- touch record and preview -----------------------------------------------------------------


def draw_square(emu: DobotEmulator, x0: float, y0: float, side: float, z: float) -> None:
    ask(emu, c.SetPTPCmd(c.PTPMode.MOVJ_XYZ, x0, y0, 20, 0), queued=True)
    corners = [(x0, y0), (x0 + side, y0), (x0 + side, y0 + side), (x0, y0 + side), (x0, y0)]
    for x, y in corners:
        ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, x, y, z, 30), queued=True)
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, x0, y0, 20, 30), queued=True)


def test_touch_record_of_a_square(tmp_path) -> None:
    emu = DobotEmulator(paper_z_mm=0.0)
    draw_square(emu, 200, -10, 20, -3)
    (stroke,) = emu.touches
    xy = [(round(x, 6), round(y, 6)) for x, y, _ in stroke]
    assert xy[0] == xy[-1] == (200, -10)  # pen down and up at the corner
    for corner in [(220, -10), (220, 10), (200, 10)]:
        assert corner in xy
    assert all(z <= 0 for _, _, z in stroke)
    length = sum(math.dist(a[:2], b[:2]) for a, b in itertools.pairwise(stroke))
    assert length == pytest.approx(80)

    image = emu.render_png(tmp_path / "square.png", px_per_mm=4, margin_mm=5)
    saved = np.asarray(Image.open(tmp_path / "square.png"))
    assert saved.shape == image.shape == (120, 120)
    assert (saved < 128).sum() > 200
    assert saved[60, 60] == 255  # the inside of the square stays blank
    assert saved[20, 60] < 128  # the x = 220 edge is near the top: +x points up the image


def test_jump_lifts_the_pen() -> None:
    emu = DobotEmulator(paper_z_mm=0.0)
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 200, 0, -2, 30), queued=True)
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 210, 0, -2, 30), queued=True)
    ask(emu, c.SetPTPCmd(c.PTPMode.JUMP_XYZ, 230, 0, -2, 0), queued=True)
    ask(emu, c.SetCPCmd(c.CPMode.ABSOLUTE, 240, 0, -2, 30), queued=True)
    strokes = emu.touches
    assert len(strokes) == 2
    assert strokes[1][0][0] == pytest.approx(230) and strokes[1][-1][0] == pytest.approx(240)
