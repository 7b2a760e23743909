"""How fast ``calli write`` gets a glyph to the arm, and how faithfully, over a real pty.

The example glyph (永) is decomposed with the skeleton baseline, refined when a policy ships
(else written unrefined), placed 80 mm wide on a page in front of the arm and written through
DobotClient to the emulator, which paces its side of the pseudo-terminal like a 115200-baud
line. Motions execute instantly, so the time measured is the link's and the writer's; the
plan's own estimate says how long the real arm would move. The emulator's drawing (line widths
from z through the inverse of width→z) is then compared with ``calli render`` of the same
trajectory at the same scale.

    python scripts/robot_write.py --repeat 3
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

try:
    import calli  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from calli import formats
from calli.calibrate import make_calibration
from calli.formats import WidthToZ
from calli.plan import load_drawing
from calli.robot.client import DobotClient, open_port
from calli.robot.emulator import DobotEmulator
from calli.robot.execute import execute
from calli.robot.motion import plan_motion, width_from_z

ROOT = Path(__file__).resolve().parents[1]
GLYPH = ROOT / "calli" / "data" / "examples" / "yong.png"
SIZE_MM, PX_PER_MM = 80.0, 4.0
PAGE = ((0.0, -1.0, 290.0), (-1.0, 0.0, 40.0))  # page top edge 290 mm out, centred
BOUNDS = (290.0 - SIZE_MM, 40.0 - SIZE_MM, 290.0, 40.0)


def glyph_trajectory(image: Path, tool: str) -> formats.Trajectory:
    from calli.decompose.methods import make
    from calli.errors import ModelError
    from calli.io import read_image
    from calli.refine import infer

    strokes = make("skeleton")(read_image(image), source=image.name)
    try:
        return infer.refine(strokes, tool)
    except ModelError:
        return infer.unrefined(strokes, tool)


def run(baud: int, repeat: int, image: Path, tool: str) -> None:
    from calli.render import ink

    traj = glyph_trajectory(image, tool)
    cal = make_calibration(
        page_to_robot=PAGE,
        page_width_mm=SIZE_MM,
        page_height_mm=SIZE_MM,
        width_to_z=WidthToZ("linear", ((0.0, 0.0), (8.0, -6.0)), (0.0, 8.0)),
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "glyph.trajectory.json"
        path.write_text(formats.dumps(traj))
        plan = plan_motion(load_drawing(path, size_mm=SIZE_MM), cal)
    summary = plan.summary()
    times, rates, score = [], [], 0.0
    for _ in range(repeat):
        emu = DobotEmulator(baud=baud or None, paper_z_mm=cal.touch_mm)
        port = emu.start()
        try:
            with DobotClient(open_port(port, baud or 115200)) as client:
                start = time.perf_counter()
                report = execute(plan, client)
                elapsed = time.perf_counter() - start
        finally:
            emu.stop()
        times.append(elapsed)
        rates.append(emu.commands_received / elapsed)
        drawn = emu.render_png(
            None,
            px_per_mm=PX_PER_MM,
            bounds_mm=BOUNDS,
            width_mm=lambda z: width_from_z(cal.width_to_z, z),
        )
        a, b = drawn < 128, ink(traj, size=round(SIZE_MM * PX_PER_MM)) > 0.5
        score = float((a & b).sum() / max(1, (a | b).sum()))
    pacing = f"paced at {baud} baud" if baud else "unpaced"
    print(f"glyph {image.name} ({traj.provenance.method}, {tool}): {summary.text()}")
    print(
        f"over a pty ({pacing}): {np.median(times):.2f} s/glyph, "
        f"{np.median(rates):.0f} requests/s ({report.commands} queued commands, "
        f"{emu.commands_received} requests in all, {report.resends} re-sends); "
        f"the arm itself would move for about {summary.estimate_s:.0f} s"
    )
    print(f"emulator drawing vs calli render at {PX_PER_MM:g} px/mm: IoU {score:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baud", type=int, default=115200, help="emulated line rate; 0 = none")
    parser.add_argument("--repeat", type=int, default=3, help="runs (the median is printed)")
    parser.add_argument("--glyph", type=Path, default=GLYPH, help="glyph image to write")
    parser.add_argument("--tool", default="brush", choices=["brush", "fude", "marker"])
    args = parser.parse_args()
    run(args.baud, max(1, args.repeat), args.glyph, args.tool)


if __name__ == "__main__":
    main()
