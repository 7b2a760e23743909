"""Foreign SVGs for the arm: commands before and after flattening to a tolerance.

Two SVGs: one made by vpype (Hershey text, a circle and a rectangle on an A6 page; vpype writes
every curve as a polyline sampled every 0.1 mm) and one written by hand with cubic and arc
curves, a filled shape and a ``<text>``. For each it prints what the old reader sent (a point
every 0.5 mm along every path) and what calli sends now (curves flattened to
``FLATTEN_TOL_MM``, straight runs merged), the largest distance of the drawn polyline from the
true path, the link time at 250 commands/s, and the arm's motion time from the plan. Then it
writes each SVG through the emulator over a pty paced at 115200 baud and times the link.

    python scripts/robot_svg.py
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

try:
    import calli  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

HAND_SVG = """<?xml version="1.0"?>
<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="70mm" viewBox="0 0 100 70">
  <path d="M 8 40 C 20 5, 40 70, 52 35 S 80 10, 92 35" stroke="black" fill="none"/>
  <path d="M 10 60 A 12 8 0 0 1 34 60 A 12 8 0 0 1 58 60" stroke="black" fill="none"/>
  <circle cx="80" cy="55" r="9" stroke="black" fill="none"/>
  <rect x="62" y="5" width="28" height="14" rx="3" fill="black"/>
  <path d="M 10 10 Q 25 0 40 10 T 70 10" stroke="black" fill="none"/>
  <text x="10" y="25" font-size="8">calli</text>
</svg>
"""


def vpype_svg(path: Path) -> bool:
    exe = shutil.which("vpype")
    if exe is None:
        return False
    cmd = [exe, "text", "-s", "24", "calli writes", "circle", "60mm", "40mm", "15mm"]
    cmd += ["rect", "10mm", "50mm", "30mm", "20mm", "layout", "-m", "5mm", "a6", "write", path]
    subprocess.run([str(c) for c in cmd], check=True, capture_output=True)
    return True


def old_points(path: Path, step_mm: float = 0.5) -> list[int]:
    """Points per subpath the old reader sent: one every ``step_mm`` along the path."""
    from svgelements import SVG, Shape, Text
    from svgelements import Path as SPath

    from calli.plan import MM_PER_CSS_PX

    out = []
    for el in SVG.parse(str(path), reify=True).elements():
        if isinstance(el, Text) or not isinstance(el, Shape):
            continue
        if (el.stroke is None or el.stroke.value is None) and (
            el.fill is None or el.fill.value is None
        ):
            continue
        for sub in SPath(el).as_subpaths():
            length = SPath(sub).length(error=1e-3)
            if length:
                out.append(max(2, int(np.ceil(length / (step_mm / MM_PER_CSS_PX))) + 1))
    return out


def true_paths(path: Path, step_mm: float = 0.01) -> list[np.ndarray]:
    """Every subpath sampled densely (mm), for measuring the flattening error."""
    from svgelements import SVG, Shape, Text
    from svgelements import Path as SPath

    from calli.plan import MM_PER_CSS_PX

    out = []
    for el in SVG.parse(str(path), reify=True).elements():
        if isinstance(el, Text) or not isinstance(el, Shape):
            continue
        for sub in SPath(el).as_subpaths():
            sub = SPath(sub)
            length = sub.length(error=1e-4) * MM_PER_CSS_PX
            if length:
                n = max(2, int(length / step_mm))
                out.append(np.asarray(sub.npoint(np.linspace(0, 1, n)), float) * MM_PER_CSS_PX)
    return out


def max_deviation(dense: np.ndarray, poly: np.ndarray) -> float:
    """The largest distance (mm) of a dense sample of a path from a polyline."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    worst = 0.0
    for chunk in np.array_split(dense, max(1, len(dense) // 2000)):
        ap = chunk[:, None, :] - a[None]
        t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
        d = np.linalg.norm(ap - t[..., None] * ab, axis=-1).min(axis=1)
        worst = max(worst, float(d.max()))
    return worst


def write_s(plan) -> float:
    """Seconds to write ``plan`` through the emulator over a pty paced at 115200 baud."""
    import time

    from calli.robot.client import DobotClient, open_port
    from calli.robot.emulator import DobotEmulator
    from calli.robot.execute import execute

    emu = DobotEmulator(baud=115200, paper_z_mm=plan.touch_mm)
    port = emu.start()
    try:
        with DobotClient(open_port(port, 115200)) as client:
            start = time.perf_counter()
            execute(plan, client)
            return time.perf_counter() - start
    finally:
        emu.stop()


def report(name: str, path: Path) -> None:
    from calli.calibrate import make_calibration
    from calli.plan import FLATTEN_TOL_MM, load_drawing
    from calli.robot.motion import plan_motion

    before = old_points(path)
    d = load_drawing(path)
    after = [len(s.xy_mm) for s in d.strokes]
    dev = max(max_deviation(t, s.xy_mm) for t, s in zip(true_paths(path), d.strokes, strict=True))
    cmds_before, cmds_after = sum(n + 2 for n in before), sum(n + 2 for n in after)
    w, h = d.extent_mm
    cal = make_calibration(
        page_width_mm=w, page_height_mm=h, page_to_robot=((0, 1, 190), (1, 0, -w / 2)),
        check=False,
    )  # fmt: skip
    plan = plan_motion(d, cal)
    assert plan.summary().commands == cmds_after
    written = write_s(plan)
    print(
        f"| {name} | {len(after)} | {d.length_mm():.0f} | {cmds_before} | {cmds_after} | "
        f"{cmds_before / 250:.1f} → {cmds_after / 250:.1f} | {written:.1f} | "
        f"{plan.estimate_s():.0f} | "
        f"{dev:.3f} (tol {FLATTEN_TOL_MM}) | {'; '.join(d.notes) or '-'} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="copy the SVGs here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        hand = Path(tmp) / "hand.svg"
        hand.write_text(HAND_SVG)
        made = Path(tmp) / "vpype.svg"
        print(
            "| SVG | paths | mm | commands before | after | link s @250/s | written over pty s "
            "| motion s | max deviation mm | notes |"
        )
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        if vpype_svg(made):
            report("vpype text + circle + rect (A6)", made)
        report("hand: cubic, quadratic, arcs, fill, text", hand)
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for p in (hand, made):
                if p.exists():
                    shutil.copy(p, args.keep / p.name)


if __name__ == "__main__":
    main()
