"""Order-exact among the correctly segmented glyphs of a benchmark set (final figures only:
nothing is chosen on these).

A glyph is correctly segmented when it has the GT number of strokes and every GT stroke is
matched one-to-one (:func:`calli.bench.percharacter.evaluate`); among those, order-exact is
glyph-exact. Prints, per spec, both counts and glyph-exact over the set.

    python scripts/order_bench.py [--set kaiti200] SPEC...
"""

import argparse

from calli.bench import percharacter
from calli.bench.groundtruth import load_set
from calli.decompose.methods import make


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", default="kaiti200")
    ap.add_argument("specs", nargs="+")
    a = ap.parse_args()
    glyphs = load_set(a.set)
    print(f"| spec ({a.set}) | correctly segmented | order-exact among them | glyph-exact |")
    print("| --- | --- | --- | --- |")
    for spec in a.specs:
        run = make(spec)
        seg = exact = 0
        for g in glyphs:
            r = percharacter.evaluate(run(g.image, char=g.char), g.medians, g.ink.shape)
            ok = r["count_exact"] and r["matched"] == r["n_gt"]
            seg += ok
            exact += ok and r["glyph_exact"]
        share = 100 * exact / max(len(glyphs), 1)
        print(f"| {spec} | {seg} of {len(glyphs)} | {exact} of {seg} | {share:.1f} % |")


if __name__ == "__main__":
    main()
