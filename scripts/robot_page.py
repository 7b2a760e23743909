"""A text written by the (emulated) arm: compose, refine for a tool, write over a real pty.

The text is laid out with ``calli compose`` (AR PL KaitiM GB, Debian's fonts-arphic-gkai00mp),
refined glyph by glyph, planned on a page upright for a person facing the robot and written
through DobotClient to the emulator over a pseudo-terminal paced like a 115200-baud line. It
prints the link figures and the IoU of the emulator's drawing against ``calli render`` of the
same trajectory, split into its causes:

- pen model: the arm's pen draws a round dot of the width z gives; ``calli render`` draws the
  tool's footprint (the fude's ellipse, 1.2× longer along theta; the brush's tip);
- z limiter: ``plan_motion`` bounds how fast z changes per mm, which only ever lightens;
- the rest: the emulator against the plan's own points, drawn the same way (should be 1).

Then it cuts the run (a lost link between glyphs and in the middle of a glyph), resumes, and
compares the result with the uninterrupted drawing. With ``--picture`` it writes the README's
page picture: calli's render on the left, what the arm drew on the right.

    python scripts/robot_page.py --text 永字八法 --tool fude --picture docs/compose-page.png
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

try:
    import calli  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

FONT = Path("/usr/share/fonts/truetype/arphic-gkai00mp/gkai00mp.ttf")
PX_PER_MM = 4.0


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def disc_render(traj, px_per_mm: float) -> np.ndarray:
    """The trajectory drawn as the arm's pen draws it: round dots of the tool's width."""
    from calli.robot.emulator import stamp_discs
    from calli.utensils import get_tool

    tool = get_tool(traj.tool.name, traj.tool.params)
    s = px_per_mm * traj.page.width_mm / traj.canvas.width_px
    h = round(traj.canvas.height_px * s)
    w = round(traj.canvas.width_px * s)
    lines = [p[:, :2] * s - 0.5 for p in traj.strokes]
    widths = [np.array([tool.width_px(r) for r in p[:, 2]]) * s for p in traj.strokes]
    return stamp_discs((h, w), lines, widths) > 0.5


def write_through_pty(plan, baud: int, cut=None, journal=None, resume=False, emu=None):
    from calli.robot.client import DobotClient, open_port
    from calli.robot.emulator import DobotEmulator
    from calli.robot.execute import execute

    emu = emu or DobotEmulator(baud=baud or None, paper_z_mm=plan.touch_mm)
    port = emu.start()
    try:
        with DobotClient(open_port(port, baud or 115200)) as client:
            start = time.perf_counter()
            report = execute(plan, client, journal=journal, resume=resume, progress=cut)
            return emu, report, time.perf_counter() - start
    finally:
        emu.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--text", default="永字八法")
    parser.add_argument("--tool", default="fude", choices=["brush", "fude", "marker"])
    parser.add_argument("--page", type=float, nargs=2, default=(100.0, 100.0), metavar="MM")
    parser.add_argument("--glyph-mm", type=float, default=40.0)
    parser.add_argument("--baud", type=int, default=115200, help="emulated line rate; 0 = none")
    parser.add_argument("--picture", type=Path, help="write the page picture here (PNG)")
    parser.add_argument("--keep", type=Path, help="write the page and trajectory files here")
    args = parser.parse_args()

    from calli import formats
    from calli.calibrate import make_calibration, page_from_entry
    from calli.compose import Layout, compose, refine_page
    from calli.errors import RobotError
    from calli.formats import WidthToZ
    from calli.plan import load_drawing
    from calli.render import ink
    from calli.robot.journal import Journal
    from calli.robot.motion import draw_on_page, plan_motion

    w_mm, h_mm = args.page
    t0 = time.perf_counter()
    layout = Layout(page_mm=(w_mm, h_mm), glyph_mm=args.glyph_mm, margin_mm=5.0, line_mm=6.0)
    page = compose(args.text, FONT, layout)
    t1 = time.perf_counter()
    traj = refine_page(page, args.tool)
    t2 = time.perf_counter()
    print(
        f"compose {args.text!r}: {len(page.page.glyphs)} glyphs, {len(page.strokes)} strokes "
        f"in {t1 - t0:.1f} s; refine ({args.tool}) {len(traj.strokes)} strokes in {t2 - t1:.1f} s"
    )
    out = args.keep or Path("/tmp")
    out.mkdir(parents=True, exist_ok=True)
    (out / "page.json").write_text(formats.dumps(page))
    tpath = out / f"page-{args.tool}.json"
    tpath.write_text(formats.dumps(traj))

    cal = make_calibration(
        page_to_robot=page_from_entry((300.0 - h_mm, -w_mm / 2), 90.0),  # upright, facing
        page_width_mm=w_mm,
        page_height_mm=h_mm,
        width_to_z=WidthToZ("linear", ((0.0, 0.0), (8.0, -6.0)), (0.0, 8.0)),
    )
    drawing = load_drawing(tpath)
    plan = plan_motion(drawing, cal)
    summary = plan.summary()
    emu, report, elapsed = write_through_pty(plan, args.baud)
    rate = emu.commands_received / elapsed
    print(f"plan: {summary.text()}")
    print(
        f"written over a pty at {args.baud or 'unpaced'} baud: {elapsed:.1f} s, "
        f"{report.commands} queued commands, {emu.commands_received} requests "
        f"({rate:.0f} requests/s, {report.commands / elapsed:.0f} queued commands/s)"
    )

    # The IoU question: which side models the pen differently?
    size = round(w_mm * PX_PER_MM)
    rendered = ink(traj, size=size) > 0.5
    robot = draw_on_page(plan, [np.asarray(t) for t in emu.touches], PX_PER_MM) < 128
    planned = draw_on_page(plan, [s.points_mm[:, :3] for s in plan.strokes], PX_PER_MM) < 128
    discs = disc_render(traj, PX_PER_MM)
    free = plan_motion(drawing, cal, max_dz_per_mm=float("inf"))
    unlimited = draw_on_page(free, [s.points_mm[:, :3] for s in free.strokes], PX_PER_MM) < 128
    print("IoU at 4 px/mm                                      ")
    print(f"  emulator drawing vs calli render (footprints)  {iou(robot, rendered):.3f}")
    print(f"  round dots of the tool's width vs calli render {iou(discs, rendered):.3f}")
    print(f"  plan without the z limiter vs round dots        {iou(unlimited, discs):.3f}")
    print(f"  plan (z limited) vs plan without the limiter    {iou(planned, unlimited):.3f}")
    print(f"  emulator drawing vs the plan drawn the same way {iou(robot, planned):.3f}")
    print(
        f"  ink px: render {rendered.sum()}, round dots {discs.sum()}, "
        f"unlimited {unlimited.sum()}, plan {planned.sum()}, emulator {robot.sum()}"
    )

    # Resume on a page: cut between glyphs and inside a glyph, then resume.
    from calli.robot.emulator import DobotEmulator, Faults

    firsts = {}
    for s in plan.strokes:
        firsts.setdefault(s.glyph, s.index)
    cases = {
        "between glyphs 2 and 3": (firsts[2] - 1, "done"),
        "mid-glyph (glyph 3)": (firsts[2] + 1, "send"),
    }
    for name, (k, phase) in cases.items():
        emu2 = DobotEmulator(baud=args.baud or None, paper_z_mm=plan.touch_mm)

        def cut(p, k=k, phase=phase, emu2=emu2) -> None:
            if p.stroke == k and p.phase == phase and (phase == "done" or p.sent == 10):
                emu2.set_faults(Faults(disconnect_after=emu2.commands_received))

        jpath = out / "page.journal.json"
        journal = Journal.create(jpath, plan)
        try:
            write_through_pty(plan, args.baud, cut, journal, emu=emu2)
        except RobotError as e:
            stopped = f"{type(e).__name__} after {len(journal.completed)} strokes"
        emu2.reconnect()
        emu2.stop()
        again = Journal.open(jpath, plan, resume=True)
        _, rep, _ = write_through_pty(plan, args.baud, journal=again, resume=True, emu=emu2)
        resumed = draw_on_page(plan, [np.asarray(t) for t in emu2.touches], PX_PER_MM) < 128
        print(
            f"cut {name}: {stopped}; resumed {len(rep.drawn)} strokes, {len(rep.skipped)} "
            f"skipped; IoU against the uninterrupted drawing {iou(resumed, robot):.4f}"
        )

    if args.picture:
        from calli.io import write_atomic
        from calli.robot.emulator import png_bytes

        left = np.where(rendered, 0, 255).astype(np.uint8)
        right = np.where(robot, 0, 255).astype(np.uint8)
        gap = np.full((left.shape[0], 12), 200, np.uint8)
        sheet = np.hstack([left, gap, right[: left.shape[0], : left.shape[1]]])
        write_atomic(args.picture, png_bytes(sheet))
        print(f"wrote {args.picture}")


if __name__ == "__main__":
    main()
