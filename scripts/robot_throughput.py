"""How many queued CP commands per second DobotClient gets through a real pseudo-terminal.

The emulator serves a pty and, by default, paces its side like a 115200-baud line (10 bits per
byte), so the figure approximates the wire-bound rate of a real Magician; ``--baud 0`` removes
the pacing to measure the Python overhead alone. Motions execute instantly, so the queue never
fills and only the stop-and-wait round trips (plus the occasional left-space query) count.
The second figure is what ``calli write`` gets: the same link through ``execute``, which also
polls the alarms every few commands and waits for each stroke to finish.

    python scripts/robot_throughput.py -n 2000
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

from calli.robot import commands as c
from calli.robot.client import DobotClient
from calli.robot.emulator import DobotEmulator


def run(n: int, baud: int) -> float:
    """Send ``n`` queued CP commands and return commands per second."""
    emulator = DobotEmulator(baud=baud or None, paper_z_mm=-100.0)
    path = emulator.start()
    try:
        with DobotClient.open(path, baud or 115200) as robot:
            robot.clear_alarms()
            robot.start_queue()
            for i in range(20):  # warm up the port and the caches
                robot.cp(200.0 + i % 10, 0.0, 10.0, 50.0)
            start = time.perf_counter()
            for i in range(n):
                robot.cp(200.0 + i % 20, -10.0 + i % 7, 10.0, 50.0)
            elapsed = time.perf_counter() - start
            robot.check_alarms()
            assert robot.resends == 0, "the benchmark should run without retries"
    finally:
        emulator.stop()
    return n / elapsed


def run_execute(n: int, baud: int) -> tuple[float, int]:
    """Write a plan of about ``n`` queued commands with ``execute``; (commands/s, commands)."""
    import numpy as np

    from calli.calibrate import make_calibration
    from calli.plan import Drawing, PageStroke
    from calli.robot.execute import execute
    from calli.robot.motion import plan_motion

    per = 100  # points per stroke
    t = np.linspace(0.0, 1.0, per)
    strokes = tuple(
        PageStroke(
            np.column_stack([5 + 70 * t, np.full(per, 5.0 + (k % 70))]),
            np.full(per, 1.0),
            np.full(per, np.nan),
        )
        for k in range(max(1, n // (per + 2)))
    )
    plan = plan_motion(Drawing(strokes, None, "bench", (80.0, 80.0)), make_calibration())
    emulator = DobotEmulator(baud=baud or None, paper_z_mm=0.0)
    path = emulator.start()
    try:
        with DobotClient.open(path, baud or 115200) as robot:
            report = execute(plan, robot)
    finally:
        emulator.stop()
    return report.commands / report.elapsed_s, report.commands


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=2000, help="queued CP commands to send")
    parser.add_argument("--baud", type=int, default=115200, help="emulated line rate; 0 = none")
    args = parser.parse_args()
    rate = run(args.n, args.baud)
    request = len(c.SetCPCmd().request(queued=True).encode())
    reply = request - 17 + 8  # the reply carries the uint64 index instead of the 17-byte params
    bound = f", wire bound {args.baud / 10 / (request + reply):.0f}/s" if args.baud else ""
    pacing = f"paced at {args.baud} baud" if args.baud else "unpaced"
    print(f"{args.n} queued CP commands over a pty ({pacing}): {rate:.0f} commands/s{bound}")
    rate, sent = run_execute(args.n, args.baud)
    print(f"{sent} commands through execute (alarms polled, {pacing}): {rate:.0f} commands/s")


if __name__ == "__main__":
    main()
