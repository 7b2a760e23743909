"""What the flat marker can and cannot reach, on the default (fitted) strokes of benchmark glyphs.

A rigid nib L long and t thick, moving at an angle φ to its long side, draws a trace
L·sin φ + t·cos φ wide: anything from t to sqrt(L² + t²). The marker is written three ways:
with the nib held at a fixed 45° (calli's unrefined marker before the residual policies), with
the nib turned at every point to the stroke's width (calli.utensils.Marker.nib_angle, today's
unrefined marker and the policy's zero action), and refined by the policy. For each: IoU with
the glyph, the glyph's share left uninked ("missed") and ink off the glyph as a share of the
glyph ("outside"). And how many of the coarse strokes' points ask a width the nib cannot give.

    python scripts/refine_marker.py [--n 50] [--weights W] [--picture docs/refine-marker-reach.png]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from refine_quality import subset


def fixed_45(traj):
    """The same poses with the nib held at 45°."""
    strokes = tuple(np.column_stack([p[:, :3], np.full(len(p), 45.0)]) for p in traj.strokes)
    return replace(traj, strokes=strokes)


def errors(drawn: np.ndarray, glyph: np.ndarray) -> tuple[float, float, float]:
    n = max(int(glyph.sum()), 1)
    inter = int((drawn & glyph).sum())
    union = max(int((drawn | glyph).sum()), 1)
    return inter / union, int((glyph & ~drawn).sum()) / n, int((drawn & ~glyph).sum()) / n


def error_picture(drawn: np.ndarray, glyph: np.ndarray, label: str, size: int) -> np.ndarray:
    """Black: ink on the glyph; red: glyph missed; blue: ink outside the glyph."""
    import cv2

    img = np.full((*glyph.shape, 3), 255, np.uint8)
    img[drawn & glyph] = (40, 40, 40)
    img[glyph & ~drawn] = (230, 60, 60)  # RGB
    img[drawn & ~glyph] = (30, 140, 230)
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST)
    cv2.putText(img, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.pad(img, ((3, 3), (3, 3), (0, 0)), constant_values=255)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--set", default="kaiti200")
    ap.add_argument("--weights", default=None, help="marker policy (default: the shipped one)")
    ap.add_argument("--picture", default=None, help="write the error pictures here (PNG)")
    ap.add_argument("--show", type=int, default=4, help="glyphs in the picture")
    args = ap.parse_args()

    from calli.bench.groundtruth import load_set
    from calli.decompose.methods import make
    from calli.decompose.spec import DEFAULT
    from calli.io import png_bytes, write_atomic
    from calli.refine.glyphs import stroke_samples
    from calli.refine.infer import load_policy, refine, unrefined
    from calli.render import ink
    from calli.utensils import Marker

    glyphs = subset(load_set(args.set), args.n)
    run = make(DEFAULT)
    policy = load_policy("marker", args.weights)
    nib = Marker()
    w_px = 256
    big, small = nib.length * w_px, nib.thickness * w_px
    rows: dict[str, list] = {"nib fixed at 45°": [], "nib turned to the width": [], "refined": []}
    widths, panels = [], []
    for i, g in enumerate(glyphs):
        s = run(g.image)
        scale = w_px / s.canvas.width_px
        widths += [xyw[:, 2] * scale for xyw in stroke_samples(s, 4.0 * s.canvas.width_px / 256)]
        raw = unrefined(s, "marker")
        ways = {
            "nib fixed at 45°": fixed_45(raw),
            "nib turned to the width": raw,
            "refined": refine(s, "marker", policy=policy),
        }
        row = []
        for name, traj in ways.items():
            drawn = ink(traj) > 0.5
            rows[name].append(errors(drawn, g.ink))
            if i < args.show:
                row.append(error_picture(drawn, g.ink, f"{name} {rows[name][-1][0]:.3f}", 256))
        if row:
            panels.append(np.hstack(row))
    w = np.concatenate(widths)
    print(f"{args.set}, {len(glyphs)} glyphs, default strokes ({DEFAULT}), flat marker\n")
    print("| marker written | IoU | glyph missed | ink outside (share of the glyph) |")
    print("| --- | ---: | ---: | ---: |")
    for name, v in rows.items():
        a = np.array(v)
        print(f"| {name} | {a[:, 0].mean():.3f} | {a[:, 1].mean():.3f} | {a[:, 2].mean():.3f} |")
    print(
        f"\nnib: t = {small:.1f} px, L = {big:.1f} px, widest trace {np.hypot(big, small):.1f} px "
        f"(256 px canvas); the coarse strokes' {len(w)} points ask {np.median(w):.1f} px "
        f"(median): {100 * (w < small).mean():.1f} % narrower than the nib's thickness, "
        f"{100 * (w > np.hypot(big, small)).mean():.2f} % wider than its widest trace"
    )
    if args.picture and panels:
        sheet = np.vstack(panels)
        write_atomic(args.picture, png_bytes(sheet))
        print(f"wrote {args.picture}")


if __name__ == "__main__":
    main()
