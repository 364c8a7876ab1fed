"""The correlation ceiling a bench-sensor stand-in's readout noise sets (docs/surrogate.md,
"The noise ceiling").

    python3 bench/standin_ceiling.py NOISY NOISELESS

NOISY is a stand-in dataset (`dataset build --response bench-stand-in`) and NOISELESS the
same objects and poses built with `noise = 0` in the `--physics` file's [readout] (every
other setting the same). The noiseless fields are a perfect model of everything but the
noise: they are scored against the noisy ones per view, as `compare-fields` scores (MAE
and RMSE over all readings, Pearson and Spearman across each view's channels, averaged).
Then the noise is modelled, |F + sigma' n| on the noiseless fields F, with
sigma' = sigma sqrt(1 + 1/64) for the reading's and the 64-frame baseline's noise, for a
range of sigma. Objects the noiseless dataset has not built yet are left out.
Needs numpy, scipy and safetensors.
"""
import glob
import os
import sys

import numpy as np
from safetensors.numpy import load_file
from scipy.stats import spearmanr


def per_view(p, t):
    pr = np.mean([np.corrcoef(a, b)[0, 1] for a, b in zip(p, t)])
    sr = np.mean([spearmanr(a, b)[0] for a, b in zip(p, t)])
    return pr, sr


def main():
    noisy, clean = sys.argv[1], sys.argv[2]
    F, T = [], []
    for rec in sorted(glob.glob(os.path.join(clean, "objects", "*.sha256"))):
        k = os.path.basename(rec)[: -len(".sha256")]
        a = load_file(os.path.join(noisy, "objects", k + ".safetensors"))
        b = load_file(os.path.join(clean, "objects", k + ".safetensors"))
        assert np.allclose(a["poses"], b["poses"]), f"{k}: not the same poses"
        F.append(b["fields"])
        T.append(a["fields"])
    F = np.concatenate(F).astype(float)
    T = np.concatenate(T).astype(float)
    pr, sr = per_view(F, T)
    print(f"{len(F)} views; readings under 0.002: {(T < 0.002).mean():.1%}")
    print(f"measured: MAE {np.abs(F - T).mean():.5f} RMSE {np.sqrt(((F - T) ** 2).mean()):.5f} PCC {pr:.4f} SRC {sr:.4f}")
    rng = np.random.default_rng(0)
    for s in [3e-4, 2e-4, 1e-4, 5e-5, 3e-5, 1e-5]:
        n = np.abs(F + s * np.sqrt(1 + 1 / 64) * rng.standard_normal(F.shape))
        pr, sr = per_view(F, n)
        print(f"modelled sigma {s:.0e}: PCC {pr:.4f} SRC {sr:.4f}")


if __name__ == "__main__":
    main()
