"""Wall time of short calli calls, start-up included (median of N, the calls interleaved).

python scripts/cli_startup.py [N]

Besides ``calli --help`` and ``calli validate``, a one-glyph ``calli decompose`` (the default
method, and ``--no-fit``) next to the floor a shell user could hope for: a minimal Python script
that imports numpy, OpenCV and scikit-image and reads the same PNG. The ratio is the issue's
bar (≤ 2×). The calls take turns, so a busy machine slows them alike.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GLYPH = ROOT / "calli" / "data" / "bench" / "kaiti200" / "U+753B.png"  # 画, mid-set
FLOOR = (
    "import sys, numpy, cv2, skimage.morphology; from PIL import Image; "
    "numpy.asarray(Image.open(sys.argv[1]).convert('L'))"
)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    example = str(ROOT / "formats" / "examples" / "strokes.v1.json")
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "s.json")
        calli = [sys.executable, "-m", "calli"]
        calls = {
            "calli --help": [*calli, "--help"],
            "calli validate example": [*calli, "validate", example],
            "python: numpy+cv2+skimage, read PNG": [sys.executable, "-c", FLOOR, str(GLYPH)],
            "calli decompose g.png": [*calli, "decompose", str(GLYPH), "-o", out],
            "calli decompose g.png --no-fit": [
                *calli,
                "decompose",
                str(GLYPH),
                "--no-fit",
                "-o",
                out,
            ],
        }
        times: dict[str, list[float]] = {k: [] for k in calls}
        for _ in range(n):
            for label, args in calls.items():
                t = time.perf_counter()
                subprocess.run(args, capture_output=True, check=True, cwd=ROOT)
                times[label].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    for label, t in med.items():
        print(f"{label:38s} {t * 1000:7.0f} ms (median of {n})")
    floor = med["python: numpy+cv2+skimage, read PNG"]
    print(f"one-glyph decompose / minimal script: {med['calli decompose g.png'] / floor:.2f}×")


if __name__ == "__main__":
    main()
