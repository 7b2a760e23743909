"""Resume that cannot lie: a text of two glyphs interrupted in its first stroke, in the middle of
a glyph and between glyphs, by a lost link, an alarm, a power cycle and Ctrl-C, on controllers
whose queue clear keeps or restarts its indices. Each resumed run ends with the drawing of an
uninterrupted run, and no stroke is marked finished that the robot did not finish."""

from __future__ import annotations

import numpy as np
import pytest

from calli.errors import RobotError
from calli.formats import Calibration, WidthToZ
from calli.plan import Drawing, PageStroke
from calli.robot.client import DobotClient
from calli.robot.emulator import DobotEmulator
from calli.robot.execute import ALARM_POLL_EVERY, Progress, execute
from calli.robot.journal import Journal
from calli.robot.motion import plan_motion

SIZE_MM = 80.0
PAGE = ((0.0, -1.0, 290.0), (-1.0, 0.0, 40.0))
BOUNDS = (290.0 - SIZE_MM, 40.0 - SIZE_MM, 290.0, 40.0)


def _calibration() -> Calibration:
    return Calibration(
        robot_model="dobot-magician",
        page_width_mm=SIZE_MM,
        page_height_mm=SIZE_MM,
        page_to_robot=PAGE,
        pen_up_mm=20.0,
        touch_mm=0.0,
        width_to_z=WidthToZ("linear", ((0.0, 0.0), (8.0, -6.0)), (0.0, 8.0)),
        speed_mm_s=40.0,
        accel_mm_s2=150.0,
    )


def _page_drawing() -> Drawing:
    """Two glyphs of three strokes each, 30 points a stroke (curves, so every point counts)."""
    strokes, glyph_of = [], []
    t = np.linspace(0.0, 1.0, 30)
    for g, x0 in enumerate((45.0, 10.0)):  # right to left, as a column layout writes
        for k in range(3):
            y0 = 10.0 + 20.0 * k
            xy = np.column_stack([x0 + 25.0 * t, y0 + 6.0 * np.sin(np.pi * t)])
            width = 1.0 + 2.0 * np.sin(np.pi * t)
            strokes.append(PageStroke(xy, width, np.full(30, np.nan)))
            glyph_of.append(g)
    return Drawing(
        tuple(strokes), None, "page", (SIZE_MM, SIZE_MM), glyph_of=tuple(glyph_of),
        glyph_chars=("永", "字"),
    )  # fmt: skip


@pytest.fixture(scope="module")
def plan():
    return plan_motion(_page_drawing(), _calibration())


def _ink(emu: DobotEmulator) -> np.ndarray:
    from calli.robot.motion import width_from_z

    cal = _calibration()
    image = emu.render_png(
        None, px_per_mm=4.0, bounds_mm=BOUNDS, width_mm=lambda z: width_from_z(cal.width_to_z, z)
    )
    return image < 128


@pytest.fixture(scope="module")
def reference(plan):
    emu = DobotEmulator()
    execute(plan, DobotClient(emu.serial()))
    return emu


#: Where the run is cut: (stroke, commands of it sent, phase).
WHERE = {
    "first-stroke": (0, 12, "send"),
    "mid-glyph": (1, 20, "send"),
    "between-glyphs": (2, None, "done"),  # glyph 1 finished, glyph 2 not begun
    "lift-queued": (4, None, "wait"),  # every command of stroke 5 queued, not yet finished
}
HOW = ("disconnect", "alarm", "power-cycle", "ctrl-c")


def _interrupt(emu: DobotEmulator, how: str) -> None:
    if how == "disconnect":
        emu.set_faults(type(emu.faults)(disconnect_after=emu.commands_received))
    elif how == "alarm":
        emu.raise_alarm(0x10, "injected mid-run")
    elif how == "power-cycle":
        emu.power_cycle()
    else:
        raise KeyboardInterrupt


@pytest.mark.parametrize("keeps_index", [True, False], ids=["clear-keeps-index", "clear-resets"])
@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("where", list(WHERE))
def test_resumed_run_draws_what_an_uninterrupted_run_draws(
    plan, reference, tmp_path, where, how, keeps_index
) -> None:
    stroke, sent, phase = WHERE[where]
    # Motions take (simulated) time, so a cut lands while the arm is moving.
    emu = DobotEmulator(clear_resets_index=not keeps_index, time_scale=100.0)
    fired = []

    def cut(p: Progress) -> None:
        if not fired and p.stroke == stroke and p.phase == phase and p.sent >= (sent or 0):
            fired.append(p)
            _interrupt(emu, how)

    journal = Journal.create(tmp_path / "j.json", plan)
    with pytest.raises((RobotError, KeyboardInterrupt)):
        execute(plan, DobotClient(emu.serial()), journal=journal, progress=cut)
    assert fired
    first_run = Journal.load(tmp_path / "j.json").completed
    if how != "disconnect" and where in ("first-stroke", "mid-glyph"):
        assert stroke not in first_run
    emu.reconnect()
    again = Journal.open(tmp_path / "j.json", plan, resume=True)
    report = execute(plan, DobotClient(emu.serial()), journal=again, resume=True)
    assert Journal.load(tmp_path / "j.json").completed == set(range(len(plan.strokes)))
    assert set(report.skipped) <= first_run | {stroke}
    if how != "disconnect" and where in ("first-stroke", "mid-glyph"):
        assert stroke in report.drawn  # calli stopped it: it is known to be unfinished
    # Every stroke of the uninterrupted run is on the paper, whole, and nothing else is.
    want = [np.round(np.asarray(t)[:, :2], 3) for t in reference.touches]
    got = [np.round(np.asarray(t)[:, :2], 3) for t in emu.touches]
    for w in want:
        assert any(g.shape == w.shape and np.allclose(g, w, atol=1e-3) for g in got)
    a, b = _ink(emu), _ink(reference)
    assert (a & b).sum() / (a | b).sum() > 0.999


def test_a_finished_stroke_is_not_redrawn_after_a_lost_link(plan, reference, tmp_path) -> None:
    """The link drops once stroke 5's lift is queued; the robot finishes it and proves so."""
    emu = DobotEmulator()

    def cut(p: Progress) -> None:
        if p.stroke == 4 and p.phase == "wait":
            _interrupt(emu, "disconnect")

    journal = Journal.create(tmp_path / "j.json", plan)
    with pytest.raises(RobotError):
        execute(plan, DobotClient(emu.serial()), journal=journal, progress=cut)
    emu.reconnect()
    again = Journal.open(tmp_path / "j.json", plan, resume=True)
    report = execute(plan, DobotClient(emu.serial()), journal=again, resume=True)
    assert report.skipped == (0, 1, 2, 3, 4) and report.drawn == (5,)
    assert len(emu.touches) == len(reference.touches)


def test_a_kept_index_after_an_alarm_does_not_pass_for_a_finished_stroke(plan, tmp_path) -> None:
    """The peer's case: an alarm late in a fully queued stroke, on a controller whose clear
    keeps its index; calli's emergency lift takes the next index, past the stroke's last one.
    Even with the journal's own note gone, the robot's index is not taken as proof."""
    from calli.robot import commands as c

    emu = DobotEmulator()
    cut_at = []

    def cut(p: Progress) -> None:
        if p.stroke == 1 and p.phase == "send" and p.sent == 5:
            # the arm falls behind: the rest of the stroke is queued, not yet drawn
            emu.handle_bytes(c.SetQueuedCmdStopExec().request().encode())
        if p.stroke == 1 and p.phase == "wait" and not cut_at:
            cut_at.append(emu.current_index)
            emu.raise_alarm(0x10)

    journal = Journal.create(tmp_path / "j.json", plan)
    with pytest.raises(RobotError):
        execute(plan, DobotClient(emu.serial()), journal=journal, progress=cut)
    assert journal.fully_sent(1) and journal.known_unfinished(1)
    journal.doc["unfinished"] = None  # as if calli had been killed before noting it
    journal.save()
    emu.finish()
    last = journal.indices(1)[-1]
    assert emu.current_index > last  # the lift after the clear counted on
    again = Journal.open(tmp_path / "j.json", plan, resume=True)
    report = execute(plan, DobotClient(emu.serial()), journal=again, resume=True)
    assert 1 in report.drawn and report.skipped == (0,)


def test_an_alarm_stops_the_queueing_at_once(plan) -> None:
    emu = DobotEmulator()
    state = {}

    def cut(p: Progress) -> None:
        if p.stroke == 1 and p.sent == 10 and "at" not in state:
            emu.raise_alarm(0x10)
            state["at"] = emu.queued

    with pytest.raises(RobotError, match="alarm"):
        execute(plan, DobotClient(emu.serial()), progress=cut)
    lift = 1  # the emergency lift, queued once the alarm is cleared
    assert emu.queued - state["at"] - lift < ALARM_POLL_EVERY
    assert emu.pose.z_mm == pytest.approx(plan.pen_up_mm)
