"""Where a one-glyph ``calli refine`` call spends its time, against a bare Python start.

Every round runs, each in a fresh process, timed from launch to exit: a bare ``python -c
pass``, ``import numpy`` and ``import numpy, cv2`` (what any calli stage needs), ``calli
validate`` on the strokes file (calli's own floor: the CLI, reading and checking one file), then
``calli refine`` for each tool, and with ``--baseline`` another checkout's ``calli refine``.
Rounds interleave the commands, so that load from other processes falls on all alike; the
table gives the median of the rounds. Then the parts of one ``calli refine --tool brush``, each
round in a fresh process of each checkout: imports (numpy + cv2, typer, calli.cli, the
modules refine loads), typer building the command, reading the strokes, loading the policy,
refine() and writing the trajectory.

    python scripts/refine_speed.py [--rounds 7] [--tools brush,fude,marker] [--weights-dir D]
        [--baseline /work/main]
"""

from __future__ import annotations

import argparse
import json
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
        "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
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

    # The parts of one call, each round in a fresh process of each checkout.
    trees = {"this checkout": str(Path(__file__).resolve().parents[1])}
    if args.baseline:
        trees[f"baseline ({args.baseline})"] = str(Path(args.baseline).resolve())
    parts: dict[str, list[dict]] = {k: [] for k in trees}
    code = PARTS.format(strokes=str(strokes), out=str(tmp / "parts.json"))
    for _ in range(args.rounds):
        for k, root in trees.items():
            res = subprocess.run(
                [sys.executable, "-c", code],
                check=True,
                capture_output=True,
                text=True,
                env={**env, "PYTHONPATH": root},
                cwd=tmp,  # `python -c` puts the working folder first on sys.path
            )
            parts[k].append(json.loads(res.stdout.strip().splitlines()[-1]))
    names = list(parts["this checkout"][0])
    print("\nparts of `calli refine strokes.json --tool brush`, ms (median of fresh processes)\n")
    print("| part | " + " | ".join(trees) + " |")
    print("| --- |" + " ---: |" * len(trees))
    for n in names:
        cells = [f"{statistics.median(r[n] for r in parts[k]):.0f}" for k in trees]
        print(f"| {n} | " + " | ".join(cells) + " |")


PARTS = """
import json, time
t = [time.perf_counter()]
import numpy, cv2
t.append(time.perf_counter())
import typer
t.append(time.perf_counter())
import calli.cli as cli
t.append(time.perf_counter())
import typer.main
one = getattr(cli, "_only_the_command", lambda a: cli.app)(["refine"])
typer.main.get_command(one)
t.append(time.perf_counter())
from calli import formats
from calli.refine.infer import load_policy, refine
t.append(time.perf_counter())
s = formats.load_as({strokes!r}, formats.Strokes)
t.append(time.perf_counter())
p = load_policy("brush")
t.append(time.perf_counter())
traj = refine(s, "brush", policy=p)
t.append(time.perf_counter())
from calli.io import write_atomic
write_atomic({out!r}, formats.dumps(traj))
t.append(time.perf_counter())
names = ["import numpy + cv2", "import typer", "import calli.cli", "typer builds the command",
         "import calli.formats + calli.refine.infer", "read the strokes", "load the policy",
         "refine()", "write the trajectory"]
d = {{n: 1000 * (b - a) for n, a, b in zip(names, t, t[1:])}}
d["sum"] = 1000 * (t[-1] - t[0])
print(json.dumps(d))
"""


if __name__ == "__main__":
    main()
