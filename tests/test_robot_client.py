"""DobotClient against the emulator: every fault path, flow control, and a real pty end to end."""

from __future__ import annotations

import numpy as np
import pytest
import serial
from PIL import Image

from calli.errors import CorruptReply, PortError, RobotAlarm, RobotTimeout
from calli.robot import commands as c
from calli.robot.client import DobotClient, open_port
from calli.robot.emulator import DobotEmulator, Faults
from calli.robot.protocol import Frame

FAST = {"timeout_s": 0.05, "retries": 2, "poll_s": 0.002}


def connect(**emulator_options) -> tuple[DobotEmulator, DobotClient]:
    emu = DobotEmulator(**emulator_options)
    return emu, DobotClient(emu.serial(), **FAST)


def test_constructor_does_no_io() -> None:
    class Untouchable:
        def __getattr__(self, name):
            raise AssertionError(f"port.{name} used in a constructor")

    DobotClient(Untouchable())  # type: ignore[arg-type]


def test_basic_requests() -> None:
    _, robot = connect()
    assert robot.get_pose().x_mm == 200
    assert robot.alarms() == frozenset()
    robot.check_alarms()
    assert robot.left_space() == 64
    robot.set_ptp_coordinate_params(100, 100)
    robot.set_ptp_common_params(50, 50)
    robot.set_ptp_jump_params(15, 100)
    robot.set_ptp_joint_params([100] * 4, [100] * 4)
    robot.set_cp_params(100, 50, 100)
    robot.set_home_params(210, 0, 40)
    assert robot.home() == 1
    assert robot.ptp(220, 10, 30) == 2
    assert robot.cp(0, 5, 0, 20, absolute=False) == 3
    assert robot.wait_ms(10) == 4
    assert robot.set_cp_params(100, 50, 100, queued=True) == 5
    robot.wait_for_index(5, timeout_s=1)
    pose = robot.get_pose()
    assert (pose.x_mm, pose.y_mm, pose.z_mm) == pytest.approx((220, 15, 30))
    assert robot.current_index() == 5
    robot.stop_queue()
    robot.clear_queue()
    robot.start_queue()
    robot.force_stop()
    assert robot.resends == 0 and robot.duplicates == 0


def test_lost_reply_is_resent() -> None:
    emu, robot = connect(faults=Faults(drop_reply={1}))
    assert robot.get_pose().z_mm == 50
    assert robot.resends == 1 and emu.commands_received == 2


def test_lost_reply_to_absolute_move_is_resent_and_duplicate_noted() -> None:
    emu, robot = connect(faults=Faults(drop_reply={3}))
    assert robot.cp(210, 0, 10, 20) == 1  # commands 1 and 2: left-space query, first cp
    assert robot.cp(220, 0, 10, 20) == 3  # command 3 queued index 2, its reply was lost
    assert robot.duplicates == 1
    assert emu.current_index == 3 and emu.pose.x_mm == 220


def test_lost_reply_to_relative_move_is_not_resent() -> None:
    emu, robot = connect(faults=Faults(drop_reply={2}))
    with pytest.raises(RobotTimeout, match="not re-sent"):
        robot.cp(5, 0, 0, 20, absolute=False)
    assert emu.commands_received == 2
    assert robot.cp(5, 0, 0, 20, absolute=False) == 2  # the port is usable again


def test_silent_robot_times_out() -> None:
    emu, robot = connect(faults=Faults(drop_reply=range(1, 10)))
    with pytest.raises(RobotTimeout, match="after 3 tries"):
        robot.get_pose()
    assert emu.commands_received == 3


def test_corrupt_reply_then_retry_succeeds() -> None:
    _, robot = connect(faults=Faults(corrupt_reply={1}))
    assert robot.alarms() == frozenset()
    assert robot.resends == 1


def test_persistent_corruption_raises_corrupt_reply() -> None:
    _, robot = connect(faults=Faults(corrupt_reply=range(1, 10)))
    with pytest.raises(CorruptReply):
        robot.get_pose()


def test_echoing_port_is_a_corrupt_reply() -> None:
    # loop:// echoes the request: same id and ctrl, but no pose data in it.
    port = serial.serial_for_url("loop://", timeout=0.01)
    with pytest.raises(CorruptReply):
        DobotClient(port, **FAST).get_pose()


def test_split_replies_are_reassembled() -> None:
    _, robot = connect(faults=Faults(split_replies=True))
    assert robot.get_pose().x_mm == 200
    assert robot.cp(210, 0, 10, 20) == 1


def test_stale_bytes_cannot_answer_a_new_request() -> None:
    _, robot = connect()
    port = robot.port
    stale = c.GetPose.pack_data(c.Pose(1, 2, 3, 4, 0, 0, 0, 0))
    port._chunks.append(Frame(10, 0, stale).encode())  # a late reply to an old request
    assert robot.get_pose().x_mm == 200


def test_alarm_raises_robot_alarm() -> None:
    _, robot = connect(faults=Faults(alarm_on={1}, alarm_code=0x12))
    with pytest.raises(RobotAlarm) as err:
        robot.check_alarms()
    assert err.value.codes == (0x12,)
    robot.clear_alarms()
    robot.check_alarms()


def test_wait_for_index_stops_on_alarm() -> None:
    _, robot = connect()
    index = robot.ptp(400, 0, 0)  # out of the workspace: the planner refuses it
    with pytest.raises(RobotAlarm, match="out of workspace"):
        robot.wait_for_index(index, timeout_s=5)


def test_wait_for_index_times_out() -> None:
    _, robot = connect(time_scale=1e-3)
    index = robot.wait_ms(1000)
    with pytest.raises(RobotTimeout, match="not reached"):
        robot.wait_for_index(index, timeout_s=0.02)


def test_disconnect_raises_port_error() -> None:
    _, robot = connect(faults=Faults(disconnect_after=2))
    robot.get_pose()
    robot.get_pose()
    with pytest.raises(PortError, match="lost the serial connection"):
        robot.get_pose()


def test_flow_control_waits_for_room() -> None:
    emu, robot = connect(queue_capacity=2, time_scale=1.0)
    indices = [robot.wait_ms(2) for _ in range(6)]
    assert indices == [1, 2, 3, 4, 5, 6]
    assert emu.overflows == 0
    robot.wait_for_index(6, timeout_s=5)


def test_full_queue_times_out_or_reports_alarm() -> None:
    emu, robot = connect(queue_capacity=1)
    robot.queue_wait_s = 0.02
    robot.stop_queue()
    robot.wait_ms(1)
    with pytest.raises(RobotTimeout, match="stayed full"):
        robot.wait_ms(1)
    emu.raise_alarm(0x21)
    with pytest.raises(RobotAlarm):
        robot.wait_ms(1)
    assert emu.overflows == 0


def test_open_port_missing_is_a_one_line_port_error() -> None:
    with pytest.raises(PortError) as err:
        open_port("/dev/calli-no-such-port")
    assert "\n" not in str(err.value) and "/dev/calli-no-such-port" in str(err.value)
    with pytest.raises(PortError):
        open_port("nosuchscheme://x")


# ---- a real pseudo-terminal through pyserial --------------------------------------------------


def test_square_over_a_real_pty(tmp_path) -> None:
    emu = DobotEmulator(paper_z_mm=0.0)
    path = emu.start()
    try:
        with DobotClient.open(path, timeout_s=1.0) as robot:
            robot.clear_alarms()
            robot.start_queue()
            robot.ptp(200, 0, 20)
            for x, y in [(200, 0), (230, 0), (230, 30), (200, 30), (200, 0)]:
                robot.cp(x, y, -2, 40)
            last = robot.cp(200, 0, 20, 40)
            robot.wait_for_index(last, timeout_s=5)
            assert robot.get_pose().z_mm == pytest.approx(20)
    finally:
        emu.stop()
    (stroke,) = emu.touches
    xs = [p[0] for p in stroke]
    ys = [p[1] for p in stroke]
    assert (min(xs), max(xs), min(ys), max(ys)) == pytest.approx((200, 230, 0, 30))
    emu.render_png(tmp_path / "square.png", px_per_mm=2, margin_mm=5)
    image = np.asarray(Image.open(tmp_path / "square.png"))
    assert image.shape == (80, 80) and (image < 128).any() and image[40, 40] == 255


def test_pty_disconnect_raises_port_error() -> None:
    emu = DobotEmulator(faults=Faults(disconnect_after=1))
    path = emu.start()
    try:
        robot = DobotClient.open(path, timeout_s=0.2, retries=0)
        robot.get_pose()
        with pytest.raises(PortError):
            robot.get_pose()
        robot.close()
    finally:
        emu.stop()
