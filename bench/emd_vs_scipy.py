#!/usr/bin/env python3
"""Exact EMD: proximity3d's LAPJV against scipy.optimize.linear_sum_assignment on
the same 4,096-point clouds and the same Euclidean cost matrix, in one run.

    python3 bench/emd_vs_scipy.py [--mesh MESH] [--points 4096] [--threads 2]

Builds nothing: run `cargo build --release -p proximity3d-bench` first.
"""
import argparse, json, os, subprocess, sys, time

import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("--mesh", default="../shared/corpus/val/ocrtoc_urdf_models/green_bowl.obj")
ap.add_argument("--points", type=int, default=4096)
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--seeds", type=int, default=3)
ap.add_argument("--out", default="bench/out")
args = ap.parse_args()
os.environ["OMP_NUM_THREADS"] = os.environ["OPENBLAS_NUM_THREADS"] = str(args.threads)
from scipy.optimize import linear_sum_assignment  # noqa: E402

rows = []
for seed in range(args.seeds):
    r = subprocess.run(["target/release/proximity3d-bench", "emd", "--mesh", args.mesh, "--points", str(args.points),
                        "--threads", str(args.threads), "--seed", str(2 * seed), "--out", args.out, "--repeats", "1"],
                       check=True, capture_output=True, text=True)
    ours = json.loads(r.stdout)
    pts = np.fromfile(os.path.join(args.out, "emd_points.f64"), dtype="<f8").reshape(2, args.points, 3)
    diff = pts[0][:, None, :] - pts[1][None, :, :]
    cost = np.sqrt((diff * diff).sum(-1))
    t = time.perf_counter()
    ri, ci = linear_sum_assignment(cost)
    t_scipy = time.perf_counter() - t
    total = float(cost[ri, ci].sum())
    rel = abs(total - ours["total_cost"]) / total
    rows.append(dict(seed=seed, ours_s=ours["solve_s"], scipy_s=t_scipy, speedup=t_scipy / ours["solve_s"],
                     ours_cost=ours["total_cost"], scipy_cost=total, rel_diff=rel))
    print(json.dumps(rows[-1]), file=sys.stderr)
summary = dict(points=args.points, threads=args.threads, mesh=args.mesh,
               ours_s=float(np.median([r["ours_s"] for r in rows])),
               scipy_s=float(np.median([r["scipy_s"] for r in rows])),
               max_rel_cost_diff=max(r["rel_diff"] for r in rows))
summary["speedup"] = summary["scipy_s"] / summary["ours_s"]
print(json.dumps(summary))
