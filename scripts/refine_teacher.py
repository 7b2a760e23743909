"""What the searched residuals of a tool's teacher are made of, and how much of them a state can
predict on glyphs it has not seen.

Reads the cached searches of a training run (``OUT/TOOL/searched/*.npz``, see
calli.refine.imitate.searched_examples), matches them to their training glyphs, and reports:

- the gain each action dimension carries: the searched writing's IoU with that dimension set
  to 0 on every stroke (the others as searched);
- how the actions look: mean |a|, the share of knots at 0, and the roughness (mean |Δa|
  between neighbouring knots over mean |a|);
- how well the state (the writer's 14 inputs along the searched writing) predicts each
  dimension on glyphs not fitted: R² of a small MLP fitted on 4/5 of the glyphs, measured on
  the other 1/5 (and on the fitted ones), and the correlation of each dimension with each
  state input.

    python scripts/refine_teacher.py --tool fude --searched runs/r6/fude/searched
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from refine_quality import add_coarse_options, coarse_training_glyphs

STATE = ["h", "r", "l", "θrel", "ρ", "δa", "δx", "vx", "vy", "w", "d", "lag", "δr", "δθ"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tool", default="fude")
    ap.add_argument("--searched", required=True, help="a run's TOOL/searched folder")
    ap.add_argument("--knots", type=int, default=9)
    add_coarse_options(ap)
    ap.add_argument("--fit-steps", type=int, default=3000)
    ap.add_argument(
        "--hide",
        default="",
        help="state inputs set to 0 for the fit, comma-separated (e.g. δa,δx,δr,δθ: the "
        "previous action, which along the teacher's own writing gives the next one away)",
    )
    args = ap.parse_args()

    from calli.refine.choose import Writing
    from calli.refine.glyphs import trim_off_ink
    from calli.refine.imitate import _cache_file, gather, residual_poses
    from calli.refine.sac import prepare_glyphs, shipped_settings
    from calli.refine.writer import StrokeWriter

    s = shipped_settings(args.tool)
    kw = {"max_offset": s.max_offset, "size_offset": s.size_offset}
    data = prepare_glyphs(coarse_training_glyphs(args), s)
    data = data[: -s.held_out]
    glyphs, found = [], []
    for g in data:
        f = _cache_file(Path(args.searched), args.tool, g, kw, args.knots)
        if f.is_file():
            with np.load(f) as z:
                found.append([z[f"a{k}"] for k in range(len(g.points))])
            glyphs.append(g)
    print(f"{len(glyphs)} searched training glyphs ({args.tool}, {args.knots} knots)\n")
    dim = found[0][0].shape[1]
    names = ["along", "across", "size", "θ"][:2] + (
        ["size", "θ"] if dim == 4 else (["θ"] if args.tool == "marker" else ["size"])
    )

    # gain per dimension
    base, full, drop = [], [], np.zeros((len(glyphs), dim))
    for gi, (g, acts) in enumerate(zip(glyphs, found, strict=True)):
        env = StrokeWriter(args.tool, [g], **kw, scope="territory")

        def writing(zero=(), acts=acts, env=env, g=g):
            keep = ~np.isin(np.arange(dim), zero)
            poses = [
                trim_off_ink(residual_poses(env, k, a * keep), g.dist) for k, a in enumerate(acts)
            ]
            return Writing(env.tool, g.mask, poses).iou

        base.append(writing(range(dim)))
        full.append(writing())
        for d in range(dim):
            drop[gi, d] = writing([d])
    base, full = np.array(base), np.array(full)
    print(f"IoU unrefined {base.mean():.4f}, searched {full.mean():.4f}\n")
    print("| dimension | IoU with it at 0 | gain it carries | mean abs | knots at 0 | roughness |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    allk = [np.concatenate([a[:, d] for acts in found for a in acts]) for d in range(dim)]
    for d in range(dim):
        rough = np.mean(
            [np.abs(np.diff(a[:, d])).mean() for acts in found for a in acts if len(a) > 1]
        )
        mabs = np.abs(allk[d]).mean()
        print(
            f"| {names[d]} | {drop[:, d].mean():.4f} | {full.mean() - drop[:, d].mean():+.4f} "
            f"| {mabs:.3f} | {(allk[d] == 0).mean():.2f} | {rough / max(mabs, 1e-9):.3f} |"
        )

    # predictability from the state
    import torch

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(glyphs))
    test = set(order[: len(glyphs) // 5].tolist())
    tr = [i for i in range(len(glyphs)) if i not in test]
    te = sorted(test)
    o_tr, a_tr, _ = gather(args.tool, [glyphs[i] for i in tr], [found[i] for i in tr], kw)
    o_te, a_te, _ = gather(args.tool, [glyphs[i] for i in te], [found[i] for i in te], kw)
    hide = [STATE.index(n) for n in args.hide.split(",") if n]
    o_tr[:, hide] = 0
    o_te[:, hide] = 0
    net = torch.nn.Sequential(
        torch.nn.Linear(o_tr.shape[1], 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, 128),
        torch.nn.ReLU(),
        torch.nn.Linear(128, dim),
    )
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x, y = torch.as_tensor(o_tr), torch.as_tensor(np.clip(a_tr, -0.999, 0.999))
    for _ in range(args.fit_steps):
        idx = torch.randint(len(x), (512,))
        loss = ((torch.tanh(net(x[idx])) - y[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        p_tr = torch.tanh(net(x)).numpy()
        p_te = torch.tanh(net(torch.as_tensor(o_te))).numpy()

    def r2(p, a):
        return 1 - ((p - a) ** 2).mean(0) / a.var(0)

    print(f"\nR² of an MLP (14 -> 64 -> 128 -> {dim}) from the state, {len(tr)} glyphs fitted, ")
    print(f"{len(te)} other glyphs ({len(o_tr)} / {len(o_te)} states), hidden: {hide}\n")
    print("| dimension | R² fitted glyphs | R² other glyphs | strongest state correlations |")
    print("| --- | ---: | ---: | --- |")
    rf, rt = r2(p_tr, a_tr), r2(p_te, a_te)
    obs = np.concatenate([o_tr, o_te])
    act = np.concatenate([a_tr, a_te])
    for d in range(dim):
        c = [
            np.corrcoef(obs[:, j], act[:, d])[0, 1] if obs[:, j].std() > 0 else 0.0
            for j in range(obs.shape[1])
        ]
        top = sorted(range(len(c)), key=lambda j: -abs(c[j]))[:3]
        tops = ", ".join(f"{STATE[j]} {c[j]:+.2f}" for j in top)
        print(f"| {names[d]} | {rf[d]:.3f} | {rt[d]:.3f} | {tops} |")


if __name__ == "__main__":
    main()
