"""Bad inputs a new user tries, and what calli answers: a markdown table of exit codes and lines.

    python scripts/bad_inputs.py

Each case runs the installed ``calli`` in a fresh process in a scratch folder (stdin closed), and
the table shows the exit code and the first line of stderr (or "(nothing)"). A case passes when
the exit code is non-zero, stderr is one line, no traceback and no "internal error" shows.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CALLI = str(Path(sys.executable).with_name("calli"))


def _run(args: list[str], cwd: Path, shell: str | None = None) -> tuple[int, str]:
    if shell:
        p = subprocess.run(shell, shell=True, cwd=cwd, capture_output=True, text=True)
    else:
        p = subprocess.run([CALLI, *args], cwd=cwd, capture_output=True, text=True)
    return p.returncode, p.stderr


def _ctrl_c(cwd: Path) -> tuple[int, str]:
    """Ctrl-C two seconds into a two-worker batch of 60 glyphs."""
    src = cwd / "many"
    src.mkdir(exist_ok=True)
    from calli.resources import data_dir

    for png in sorted((data_dir() / "bench" / "kaiti200").glob("*.png"))[:60]:
        shutil.copy(png, src / png.name)
    p = subprocess.Popen(
        [CALLI, "decompose", str(src), "-o", str(cwd / "out"), "-j", "2"],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    time.sleep(4.0)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    return p.returncode, err


def main() -> int:
    from PIL import Image

    from calli.resources import data_dir, formats_dir

    tmp = Path(tempfile.mkdtemp(prefix="calli-bad-"))
    yong = tmp / "yong.png"
    shutil.copy(data_dir() / "examples" / "yong.png", yong)
    strokes = tmp / "yong.json"
    subprocess.run([CALLI, "decompose", str(yong), "-o", str(strokes)], check=True)
    cal = formats_dir() / "examples" / "calibration.v1.json"
    Image.new("1", (20000, 20000), 1).save(tmp / "huge.png")
    doc = json.loads(strokes.read_text())
    doc["strokes"][0]["segments"][0]["p0"] = [1e300, 10.0]
    (tmp / "absurd.json").write_text(json.dumps(doc))
    doc = json.loads(strokes.read_text())
    doc["version"] = 99
    (tmp / "future.json").write_text(json.dumps(doc))
    (tmp / "notes.txt").write_text("hello\n")
    w = ["write", "yong.json", "-c", str(cal)]
    cases = [
        ("`write --size abc`", [*w, "--size", "abc", "--dry-run"]),
        ("`write --at x,y`", [*w, "--at", "x,y", "--dry-run"]),
        ("`render --width eighty`", ["render", "yong.json", "--width", "eighty", "-o", "y.svg"]),
        ("a 20000² PNG", ["decompose", "huge.png"]),
        ("a coordinate of 1e300: `validate`", ["validate", "absurd.json"]),
        ("a coordinate of 1e300: `write`", ["write", "absurd.json", "-c", str(cal), "--dry-run"]),
        ("a future version", ["validate", "future.json"]),
        ("a text file as an image", ["decompose", "notes.txt"]),
        ("`render f.json | head -c 0`", None, f"{CALLI} render yong.json -f svg | head -c 0"),
        ("an output folder one cannot write", ["decompose", "yong.png", "-o", "/proc/x.json"]),
        ("a missing single input", ["decompose", "nope.png"]),
        ("`-o` equal to the input", ["decompose", "yong.png", "-o", "yong.png"]),
        ("`-o` into a missing folder", ["decompose", "yong.png", "-o", "no/such/x.json"]),
        ("an unknown method", ["decompose", "yong.png", "-m", "magic"]),
        ("a spec that contradicts itself", ["decompose", "yong.png", "-m", "skeleton+drawn"]),
        ("`--char` with two characters", ["decompose", "yong.png", "--char", "永字"]),
        ("a missing port", [*w, "--port", "/dev/ttyNOPE"]),
        ("off the page: `--at -20,0`", [*w, "--at", "-20,0", "--size", "40mm", "--dry-run"]),
    ]  # fmt: skip
    print("| bad input | exit | stderr (first line) | one line, no traceback |")
    print("| --- | ---: | --- | --- |")
    bad = 0
    for name, args, *shell in cases:
        code, err = _run(args or [], tmp, shell[0] if shell else None)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        first = lines[0] if lines else "(nothing)"
        clean = len(lines) <= 1 and "Traceback" not in err and "internal error" not in err
        ok = clean and (code != 0 or shell)
        bad += not ok
        print(f"| {name} | {code} | `{first[:110]}` | {'yes' if ok else '**no**'} |")
    code, err = _ctrl_c(tmp)
    lines = [ln for ln in err.splitlines() if ln.strip() and "decompose" not in ln[:12]]
    last = err.strip().splitlines()[-1] if err.strip() else "(nothing)"
    ok = "Traceback" not in err and code != 0
    bad += not ok
    print(f"| Ctrl-C in a `-j 2` batch | {code} | `{last[:110]}` | {'yes' if ok else '**no**'} |")
    shutil.rmtree(tmp, ignore_errors=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
