"""How long `calli --help` and `calli validate` take, start-up included (median of N runs).

python bench/cli_startup.py [N]
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def timed(args: list[str], n: int) -> float:
    times = []
    for _ in range(n):
        t = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "calli", *args], capture_output=True, check=True, cwd=ROOT
        )
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    example = str(ROOT / "formats" / "examples" / "strokes.v1.json")
    for label, args in [
        ("calli --help", ["--help"]),
        ("calli validate example", ["validate", example]),
    ]:
        print(f"{label:28s} {timed(args, n) * 1000:7.0f} ms (median of {n})")


if __name__ == "__main__":
    main()
