"""Where a one-glyph ``calli refine`` call spends its time, against a bare Python start.

Every round runs, each in a fresh process, timed from launch to exit: a bare ``python -c
pass``, ``import numpy, cv2`` (what any calli stage needs), ``calli validate`` on the strokes
file (calli's own floor: the CLI, reading and checking one file), then ``calli refine`` for each
tool. Rounds interleave the commands, so that load from other processes falls on all alike; the
table gives the median of the rounds. Then, in this process, the parts of one refine call:
importing calli.refine.infer, loading the policy, and refine() itself.

    python scripts/refine_speed.py [--rounds 7] [--tools brush,fude,marker] [--weights-dir D]
        [--baseline /work/main]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def wall(cmd: list[str], **kw) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--tools", default="brush,fude,marker")
    ap.add_argument("--weights-dir", default=None, help="folder with refine-{tool}.safetensors")
    ap.add_argument(
        "--baseline",
        default=None,
        help="another calli checkout (e.g. /work/main): its refine, with its shipped policies, "
        "runs in the same rounds",
    )
    args = ap.parse_args()
    tools = args.tools.split(",")
    calli = [sys.executable, "-m", "calli.cli"]
    if Path(sys.executable).with_name("calli").is_file():
        calli = [str(Path(sys.executable).with_name("calli"))]
    tmp = Path(tempfile.mkdtemp(prefix="calli-refine-speed-"))
    strokes = tmp / "yong.json"
    with open(tmp / "yong.png", "wb") as f:
        subprocess.run([*calli, "example"], check=True, stdout=f)
    subprocess.run([*calli, "decompose", str(tmp / "yong.png"), "-o", str(strokes)], check=True)

    def weights(tool: str) -> list[str]:
        if args.weights_dir is None:
            return []
        return ["--weights", f"{args.weights_dir}/refine-{tool}.safetensors"]

    cmds = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "python -c 'import numpy, cv2'": [sys.executable, "-c", "import numpy, cv2"],
        "calli validate strokes.json": [*calli, "validate", str(strokes)],
    }
    for tool in tools:
        out = str(tmp / f"{tool}.json")
        cmds[f"calli refine strokes.json --tool {tool}"] = [
            *calli,
            "refine",
            str(strokes),
            "--tool",
            tool,
            *weights(tool),
            "-o",
            out,
        ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    envs = dict.fromkeys(cmds, env)
    if args.baseline:
        old = {**env, "PYTHONPATH": str(Path(args.baseline).resolve())}
        for tool in tools:
            k = f"baseline ({args.baseline}): calli refine strokes.json --tool {tool}"
            cmds[k] = [*calli, "refine", str(strokes), "--tool", tool, "-o", str(tmp / "old.json")]
            envs[k] = old
    times: dict[str, list[float]] = {k: [] for k in cmds}
    for k, c in cmds.items():  # one warm-up each: the OS file cache
        wall(c, env=envs[k])
    for _ in range(args.rounds):
        for k, c in cmds.items():
            times[k].append(wall(c, env=envs[k]))
    bare = statistics.median(times["python -c pass"])
    print(
        f"one glyph (永, {args.rounds} rounds, median wall; "
        f"load average {os.getloadavg()[0]:.2f})\n"
    )
    print("| command | wall s | less a bare python start |")
    print("| --- | ---: | ---: |")
    for k, v in times.items():
        m = statistics.median(v)
        print(f"| `{k}` | {m:.3f} | {m - bare:.3f} |")

    # The parts, in process.
    t = time.perf_counter()
    from calli import formats
    from calli.refine.infer import load_policy, refine

    t_import = time.perf_counter() - t
    s = formats.load_as(str(strokes), formats.Strokes)
    print(f"\nin process: import calli.refine.infer {1000 * t_import:.0f} ms (with numpy, cv2)\n")
    print("| tool | load policy ms | refine() ms (median) |")
    print("| --- | ---: | ---: |")
    for tool in tools:
        w = None if args.weights_dir is None else f"{args.weights_dir}/refine-{tool}.safetensors"
        t = time.perf_counter()
        policy = load_policy(tool, w)
        t_load = time.perf_counter() - t
        runs = []
        for _ in range(args.rounds):
            t = time.perf_counter()
            refine(s, tool, policy=policy)
            runs.append(time.perf_counter() - t)
        print(f"| {tool} | {1000 * t_load:.1f} | {1000 * statistics.median(runs):.0f} |")


if __name__ == "__main__":
    main()
