"""The writer: plans checked before motion, width → z, marker r, the journal and resume, and a
glyph written end to end over a real pseudo-terminal and compared with calli's own render."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from calli import formats
from calli.errors import CalliError, InputError, RobotAlarm, RobotError, UnreachableError
from calli.formats import Calibration, Limits, WidthToZ
from calli.plan import Drawing, PageStroke, load_drawing
from calli.robot.client import DobotClient, open_port
from calli.robot.emulator import DobotEmulator, Faults
from calli.robot.execute import Progress, execute
from calli.robot.journal import Journal
from calli.robot.motion import limit_dz, plan_motion, preview_png, width_from_z

ROOT = Path(__file__).resolve().parent.parent
GLYPH = ROOT / "calli" / "data" / "examples" / "yong.png"
SIZE_MM, PX_PER_MM = 80.0, 4.0
#: The page in front of the arm: page +x runs along robot −y, page +y (down) along robot −x,
#: so the emulator's top view (+x up, +y left) shows the page the right way up.
PAGE = ((0.0, -1.0, 290.0), (-1.0, 0.0, 40.0))
BOUNDS = (290.0 - SIZE_MM, 40.0 - SIZE_MM, 290.0, 40.0)  # robot x_min, y_min, x_max, y_max


def calibration(**changes) -> Calibration:
    base = {
        "robot_model": "dobot-magician",
        "page_width_mm": SIZE_MM,
        "page_height_mm": SIZE_MM,
        "page_to_robot": PAGE,
        "pen_up_mm": 20.0,
        "touch_mm": 0.0,
        "width_to_z": WidthToZ("linear", ((0.0, 0.0), (8.0, -6.0)), (0.0, 8.0)),
        "speed_mm_s": 40.0,
        "accel_mm_s2": 150.0,
    }
    return Calibration(**{**base, **changes})


def drawing(*strokes, tool: str | None = None) -> Drawing:
    out = []
    for s in strokes:
        xy = np.asarray(s["xy"], float)
        w = np.broadcast_to(np.asarray(s.get("w", 1.0), float), len(xy)).copy()
        th = np.broadcast_to(np.asarray(s.get("theta", np.nan), float), len(xy)).copy()
        out.append(PageStroke(xy, w, th))
    return Drawing(tuple(out), tool, "test", (SIZE_MM, SIZE_MM))


@pytest.fixture(scope="module")
def glyph(tmp_path_factory) -> tuple[formats.Trajectory, Path]:
    """永, decomposed by the skeleton baseline, refined when a policy ships (else unrefined)."""
    from calli.errors import ModelError
    from calli.io import read_image
    from calli.refine import infer

    try:
        from calli.decompose.methods import make
    except ImportError:  # the baseline is optional: fall back to the example strokes
        strokes = formats.load_as(ROOT / "formats/examples/strokes.v1.json", formats.Strokes)
    else:
        strokes = make("skeleton")(read_image(GLYPH), source=GLYPH.name)
    try:
        traj = infer.refine(strokes, "brush")
    except ModelError:
        traj = infer.unrefined(strokes, "brush")
    path = tmp_path_factory.mktemp("glyph") / "yong.trajectory.json"
    path.write_text(formats.dumps(traj))
    return traj, path


@pytest.fixture(scope="module")
def glyph_plan(glyph):
    return plan_motion(load_drawing(glyph[1], size_mm=SIZE_MM), calibration())


def pty_client(emu: DobotEmulator, path: str, **options) -> DobotClient:
    return DobotClient(open_port(path, 115200), **{"timeout_s": 0.3, **options})


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def emulator_ink(emu: DobotEmulator, cal: Calibration) -> np.ndarray:
    image = emu.render_png(
        None,
        px_per_mm=PX_PER_MM,
        bounds_mm=BOUNDS,
        width_mm=lambda z: width_from_z(cal.width_to_z, z),
    )
    return image < 128


def xy_of(touches) -> list[np.ndarray]:
    return [np.round(np.asarray(t)[:, :2], 3) for t in touches]


# --------------------------------------------------------------------------- planning


def test_out_of_workspace_refused_before_any_byte() -> None:
    far = ((0.0, -1.0, 360.0), (-1.0, 0.0, 40.0))  # the page's far edge at x = 360 mm
    d = drawing({"xy": [(10, 60), (20, 60)]}, {"xy": [(10, 30), (30, 30)]}, {"xy": [(10, 5)]})
    emu = DobotEmulator()
    client = DobotClient(emu.serial())
    with pytest.raises(UnreachableError) as e:
        execute(plan_motion(d, calibration(page_to_robot=far)), client)
    assert emu.commands_received == 0
    message = str(e.value)
    # the pen-up travel toward stroke 2 leaves the reach before its approach point does
    assert message.startswith("pen-up travel to stroke 2 at (320.6, 26.9, 20.0) mm")
    assert message.endswith("out of reach (r 321.7 > 320 mm)")
    with pytest.raises(UnreachableError, match=r"^stroke 1, approach at \(330\.0, 30\.0, 20"):
        plan_motion(drawing({"xy": [(10, 30), (30, 30)]}), calibration(page_to_robot=far))


def test_the_offending_point_and_the_arm_limits_are_named() -> None:
    d = drawing({"xy": [(40, 40), (41, 40)]}, {"xy": [(40, 40), (40, 30), (40, 1)]})
    tight = calibration(limits=Limits(r_min_mm=80, r_max_mm=270))
    with pytest.raises(UnreachableError, match=r"^stroke 2, between points 2 and 3 at .* > 270"):
        plan_motion(d, tight)
    deep = calibration(limits=Limits(z_min_mm=-5.0))  # the map goes down to -6 mm
    with pytest.raises(UnreachableError, match=r"^stroke 1, point 1 at .*\(z -6.0 < -5 mm\)"):
        plan_motion(drawing({"xy": [(40, 40)], "w": 8.0}), deep)
    near = ((0.0, -1.0, 215.0), (-1.0, 0.0, 40.0))  # the page's near edge at x = 135 mm
    with pytest.raises(UnreachableError, match=r"^stroke 1, between points 1 and 2 .*joint J3"):
        plan_motion(drawing({"xy": [(40, 10), (40, 75)]}), calibration(page_to_robot=near))


def test_pen_up_travel_between_strokes_is_checked() -> None:
    # Both strokes are reachable, but the straight travel between them passes the base.
    page = ((1.0, 0.0, 0.0), (0.0, 1.0, -150.0))  # a large page: robot y = page y - 150
    d = drawing({"xy": [(200, 270), (201, 270)]}, {"xy": [(200, 30), (201, 30)]})
    limits = Limits(r_min_mm=210, r_max_mm=320)
    big = {"page_width_mm": 400.0, "page_height_mm": 400.0}
    with pytest.raises(UnreachableError, match=r"^pen-up travel to stroke 2 at .*r 20\d\.\d < 210"):
        plan_motion(d, calibration(page_to_robot=page, limits=limits, **big))


def test_travel_from_where_the_arm_stands_is_checked_before_moving(glyph) -> None:
    cal = calibration(limits=Limits(r_min_mm=205.0))
    plan = plan_motion(load_drawing(glyph[1], size_mm=SIZE_MM), cal)
    emu = DobotEmulator()  # stands at its home, (200, 0, 50): inside r_min
    with pytest.raises(
        UnreachableError, match=r"^pen-up travel from the arm's position to stroke 1"
    ):
        execute(plan, DobotClient(emu.serial()))
    assert emu.current_index == 0 and emu.pose.x_mm == 200.0  # nothing was queued


def test_width_to_z_is_clamped_and_rate_limited() -> None:
    d = drawing({"xy": [(10, 40), (20, 40), (30, 40), (40, 40)], "w": [0.0, 4.0, 8.0, 12.0]})
    (s,) = plan_motion(d, calibration()).strokes
    assert s.points_mm[:, 2] == pytest.approx([0.0, -3.0, -6.0, -6.0])  # clamped past 8 mm
    assert s.approach_mm[2] == s.lift_mm[2] == 20.0
    (steep,) = plan_motion(d, calibration(), max_dz_per_mm=0.1).strokes
    assert steep.points_mm[:, 2] == pytest.approx([0.0, -1.0, -2.0, -3.0])  # never deeper
    z = limit_dz(np.array([[0, 0], [1, 0], [2, 0]]), np.array([0.0, -5.0, 0.0]), 1.0)
    assert z == pytest.approx([0.0, -1.0, 0.0])
    # A stroke is never reversed: the robot points follow the page points in order.
    assert s.points_mm[:, 1] == pytest.approx([30.0, 20.0, 10.0, 0.0])


def test_marker_r_follows_theta_and_brush_r_stays() -> None:
    d = drawing({"xy": [(30, 40), (31, 40), (32, 40)], "theta": [0.0, 45.0, 90.0]}, tool="marker")
    (s,) = plan_motion(d, calibration()).strokes
    r = s.points_mm[:, 3]
    # page +x is robot −y (−90°); page +y (down) is robot −x (180°): +45° on the page is −45° r
    assert np.diff(r) == pytest.approx([-45.0, -45.0])
    assert (r[0] - -90.0) % 180.0 == pytest.approx(0.0)  # a flat tip is the same turned 180°
    assert s.turns_r and s.approach_mm[3] == r[0]
    j1 = np.degrees(np.arctan2(s.points_mm[:, 1], s.points_mm[:, 0]))
    assert np.abs(r - j1).max() <= 90.0  # J4 kept near its centre
    emu = DobotEmulator()
    execute(plan_motion(d, calibration()), DobotClient(emu.serial()))
    assert emu.pose.r_deg == pytest.approx(r[-1], abs=1e-3)  # PTP moves carried r to the arm
    (b,) = plan_motion(drawing({"xy": [(30, 40), (31, 40)], "theta": 30.0}), calibration()).strokes
    assert not b.turns_r and (b.points_mm[:, 3] == 0.0).all()


def test_summary_estimate_and_preview(glyph_plan, tmp_path) -> None:
    d = drawing({"xy": [(0, 40), (100, 40)], "w": 0.0})
    plan = plan_motion(d, calibration(page_width_mm=100, page_to_robot=((0, -1, 290), (-1, 0, 50))))
    v, a = 40.0, 150.0
    move = lambda L: L / v + v / a if v * v / a <= L else 2 * math.sqrt(L / a)  # noqa: E731
    assert plan.estimate_s() == pytest.approx(move(20) + move(100) + move(20))
    summary = glyph_plan.summary()
    assert summary.strokes == len(glyph_plan.strokes) and summary.points > 50
    assert summary.commands == summary.points + 2 * summary.strokes
    assert 0 < summary.estimate_s < 600 and "strokes" in summary.text()
    lines = glyph_plan.lines()
    assert len(lines) == summary.strokes and lines[0].startswith("stroke 1: ")
    data = preview_png(glyph_plan, tmp_path / "preview.png", 4.0)
    assert (tmp_path / "preview.png").read_bytes() == data and data[:4] == b"\x89PNG"
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert image.shape == (320, 320) and (image < 128).mean() > 0.02


# --------------------------------------------------------------------------- writing


def test_glyph_end_to_end_over_a_pty_matches_the_render(glyph, glyph_plan, capsys) -> None:
    from calli.render import ink

    traj, _ = glyph
    emu = DobotEmulator(paper_z_mm=0.0)
    path = emu.start()
    try:
        with pty_client(emu, path) as client:
            report = execute(glyph_plan, client, home=True)
    finally:
        emu.stop()
    assert report.drawn == tuple(range(len(glyph_plan.strokes))) and not report.stopped
    assert len(emu.touches) == len(glyph_plan.strokes) and not emu.alarms
    drawn = emulator_ink(emu, calibration())
    rendered = ink(traj, size=round(SIZE_MM * PX_PER_MM)) > 0.5
    score = iou(drawn, rendered)
    with capsys.disabled():
        print(f"\nemulator drawing vs calli render IoU = {score:.3f} ({traj.provenance.method})")
    assert score >= 0.95  # 0.93 before the emulator picture moved to pixel centres


def test_disconnect_then_resume_draws_each_stroke_once(glyph_plan, tmp_path) -> None:
    # cut the link halfway through sending the longest stroke, in the middle of the glyph
    longest = max(glyph_plan.strokes, key=lambda s: s.commands)
    reference = DobotEmulator()
    seen: list[int] = []

    def note(p: Progress) -> None:
        if p.stroke == longest.index and p.sent == p.commands // 2:
            seen.append(reference.commands_received)

    execute(glyph_plan, DobotClient(reference.serial()), progress=note)
    want = xy_of(reference.touches)
    emu = DobotEmulator(faults=Faults(disconnect_after=seen[0]))
    journal = Journal.create(tmp_path / "journal.json", glyph_plan)
    with pty_client(emu, emu.start()) as client, pytest.raises(RobotError):
        execute(glyph_plan, client, journal=journal)
    broken = journal.interrupted
    assert broken == longest.index and broken not in journal.completed
    done_before = journal.completed
    assert done_before == frozenset(range(broken))

    path = emu.reconnect()  # the arm kept its queue, pose and drawing
    try:
        with pty_client(emu, path) as client:
            again = Journal.open(tmp_path / "journal.json", glyph_plan, resume=True)
            report = execute(glyph_plan, client, journal=again, resume=True)
    finally:
        emu.stop()
    assert set(report.skipped) == done_before
    assert set(report.drawn) == set(range(broken, len(glyph_plan.strokes)))
    assert Journal.load(tmp_path / "journal.json").completed == set(range(len(want)))

    got = xy_of(emu.touches)
    # The interrupted stroke left a prefix of itself on the paper before the link dropped;
    # the resumed stroke redraws it along the same path. Every stroke appears exactly once.
    assert len(got) == len(want) + 1
    partial = got.pop(broken)
    stroke = want[broken]
    assert 1 <= len(partial) - 1 < len(stroke)
    assert np.allclose(partial[:-1], stroke[: len(partial) - 1], atol=1e-3)
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.shape == b.shape and np.allclose(a, b, atol=1e-3)
    # and on paper the two drawings are the same
    assert iou(emulator_ink(emu, calibration()), emulator_ink(reference, calibration())) > 0.999


def test_a_stroke_finished_before_the_disconnect_is_not_redrawn(glyph_plan, tmp_path) -> None:
    reference = DobotEmulator()
    seen: list[int] = []

    def note(p: Progress) -> None:
        if p.stroke == 1 and p.phase == "wait":
            seen.append(reference.commands_received)

    execute(glyph_plan, DobotClient(reference.serial()), progress=note)
    # the link drops right after stroke 2's lift is queued, while waiting for it to finish
    emu = DobotEmulator(faults=Faults(disconnect_after=seen[0]))
    journal = Journal.create(tmp_path / "journal.json", glyph_plan)
    with pty_client(emu, emu.start()) as client, pytest.raises(RobotError):
        execute(glyph_plan, client, journal=journal)
    assert journal.interrupted == 1 and journal.fully_sent(1) and journal.completed == {0}
    path = emu.reconnect()
    try:
        with pty_client(emu, path) as client:
            again = Journal.open(tmp_path / "journal.json", glyph_plan, resume=True)
            report = execute(glyph_plan, client, journal=again, resume=True)
    finally:
        emu.stop()
    assert report.skipped == (0, 1)  # the robot's queue index showed stroke 2 had finished
    got, want = xy_of(emu.touches), xy_of(reference.touches)
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.shape == b.shape and np.allclose(a, b, atol=1e-3)


def test_resume_refuses_another_plan(glyph_plan, tmp_path) -> None:
    Journal.create(tmp_path / "j.json", glyph_plan)
    other = plan_motion(drawing({"xy": [(10, 10), (20, 20)]}), calibration())
    with pytest.raises(InputError, match="different plan"):
        Journal.open(tmp_path / "j.json", other, resume=True)
    with pytest.raises(InputError, match="no journal"):
        Journal.open(tmp_path / "missing.json", other, resume=True)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(InputError, match="not a readable journal"):
        Journal.load(tmp_path / "bad.json")
    doc = json.loads((tmp_path / "j.json").read_text())
    assert doc["format"] == "calli.journal" and doc["plan_sha256"] == glyph_plan.checksum()


def test_corrupt_replies_are_retried(glyph_plan) -> None:
    reference = DobotEmulator()
    execute(glyph_plan, DobotClient(reference.serial()))
    emu = DobotEmulator(faults=Faults(corrupt_reply={3, 12, 40, 41, 90}))
    path = emu.start()
    try:
        with pty_client(emu, path, timeout_s=0.1) as client:
            report = execute(glyph_plan, client)
    finally:
        emu.stop()
    assert report.resends >= 5
    assert len(emu.touches) == len(reference.touches)
    for a, b in zip(xy_of(emu.touches), xy_of(reference.touches), strict=True):
        assert np.allclose(a, b, atol=1e-3)  # a duplicated absolute point adds nothing


def _spy(client: DobotClient, calls: list[str]) -> None:
    for name in ("force_stop", "clear_queue"):
        original = getattr(client, name)

        def spy(original=original, name=name):
            calls.append(name)
            return original()

        setattr(client, name, spy)


def test_ctrl_c_force_stops_and_lifts_the_pen(glyph_plan, tmp_path) -> None:
    emu = DobotEmulator(time_scale=50.0)  # motions take time, so the stop lands mid-stroke
    client = DobotClient(emu.serial())
    calls: list[str] = []

    def progress(p: Progress) -> None:
        if p.stroke == 1 and p.sent == 10:
            calls.clear()
            _spy(client, calls)
            raise KeyboardInterrupt

    journal = Journal.create(tmp_path / "j.json", glyph_plan)
    with pytest.raises(KeyboardInterrupt):
        execute(glyph_plan, client, journal=journal, progress=progress)
    assert calls[:2] == ["force_stop", "clear_queue"]
    emu.finish()
    assert emu.pose.z_mm == pytest.approx(glyph_plan.pen_up_mm)
    assert journal.interrupted == 1 and journal.completed == {0}

    stop_after = iter(range(20, -1, -1))
    emu2 = DobotEmulator()
    report = execute(
        glyph_plan, DobotClient(emu2.serial()), should_stop=lambda: not next(stop_after)
    )
    assert report.stopped and report.commands == 20
    assert emu2.pose.z_mm == pytest.approx(glyph_plan.pen_up_mm)


def test_an_alarm_aborts_and_lifts_instead_of_waiting(glyph_plan) -> None:
    emu = DobotEmulator(faults=Faults(alarm_on={30}, alarm_code=0x11))
    with pytest.raises(RobotAlarm) as e:
        execute(glyph_plan, DobotClient(emu.serial()), wait_timeout_s=5.0)
    assert 0x11 in e.value.codes and isinstance(e.value, CalliError)
    assert emu.pose.z_mm == pytest.approx(glyph_plan.pen_up_mm)


def test_the_emulator_drawing_on_the_page_matches_the_preview(glyph_plan) -> None:
    """What the emulated pen drew, mapped back onto the page (as `calli emulate --preview -c`
    shows it), is the plan's own preview: same pixel grid, no half-pixel shift."""
    from calli.robot.motion import draw_on_page, plan_runs

    emu = DobotEmulator()
    execute(glyph_plan, DobotClient(emu.serial()))
    page = plan_runs([], calibration())
    drawn = draw_on_page(page, [list(t) for t in emu.touches]) < 128
    planned = draw_on_page(glyph_plan, [s.points_mm[:, :3] for s in glyph_plan.strokes]) < 128
    assert drawn.shape == (320, 320) and drawn.sum() > 1000
    assert iou(drawn, planned) > 0.995
