#!/usr/bin/env python3
"""How far the physics field C is from a function of the prior's g (docs/physics.md).

    pip install safetensors numpy matplotlib
    python3 bench/physics_spread.py DATASET_OR_SCANS... [--png spread.png]

Reads physics scans (a physics dataset's objects/*.safetensors, or files from
`simulate --response physics`), which keep the prior's fields beside the physics
fields. It pools every (g, C) pair over sites and views, and prints one JSON object:
- the spread of C within bins of g (quantiles);
- how much of the sensor reads C > 0.01 where g = 0 (field lines reach where rays
  do not);
- the share of C's variance that the best function of g (the bin means) explains.
With --png it draws the 2D histogram.
"""

import argparse
import glob
import json
import os

import numpy as np
from safetensors.numpy import load_file


def scans(paths):
    for p in paths:
        files = sorted(glob.glob(os.path.join(p, "objects", "*.safetensors"))) if os.path.isdir(p) else [p]
        for f in files:
            t = load_file(f)
            if "prior_fields" in t:
                yield t["prior_fields"].ravel(), t["fields"].ravel()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--png")
    a = ap.parse_args()
    gs, cs, n = [], [], 0
    for g, c in scans(a.paths):
        gs.append(g)
        cs.append(c)
        n += 1
    if not gs:
        raise SystemExit("no physics scans with prior fields found")
    g, c = np.concatenate(gs), np.concatenate(cs)
    edges = np.array([0.0, 1e-9, 0.05, 0.1, 0.2, 0.3, 0.5, 1.01])
    bins = []
    mean_of_bin = np.zeros_like(c)
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (g >= lo) & (g < hi)
        if m.sum() == 0:
            continue
        q = np.quantile(c[m], [0.05, 0.25, 0.5, 0.75, 0.95])
        mean_of_bin[m] = c[m].mean()
        bins.append({"g": [float(lo), float(hi)] if lo > 0 else [0.0, 0.0], "pairs": int(m.sum()),
                     "c_quantiles_5_25_50_75_95": [float(x) for x in q]})
    zero = g == 0
    explained = 1.0 - float(np.var(c - mean_of_bin) / np.var(c))
    out = {
        "scans": n,
        "pairs": int(g.size),
        "share_g_zero": float(zero.mean()),
        "share_of_g_zero_with_c_above_0.01": float((c[zero] > 0.01).mean()) if zero.any() else None,
        "spearman": float(np.corrcoef(np.argsort(np.argsort(g)), np.argsort(np.argsort(c)))[0, 1]),
        "variance_explained_by_g_bins": explained,
        "bins": bins,
    }
    print(json.dumps(out, indent=1))
    if a.png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
        h = ax.hist2d(g, c, bins=[60, 60], range=[[0, max(0.5, float(g.max()))], [0, float(np.quantile(c, 0.999))]],
                      cmap="viridis", cmin=1, norm=matplotlib.colors.LogNorm())
        fig.colorbar(h[3], ax=ax, label="site-views")
        ax.set_xlabel("geometric prior g")
        ax.set_ylabel("physics field C = |C̃ − C0| / C0")
        ax.set_title(f"(g, C) over {n} scans, {g.size} site-views")
        fig.tight_layout()
        fig.savefig(a.png)


if __name__ == "__main__":
    main()
