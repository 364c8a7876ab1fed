#!/usr/bin/env python3
"""Recomputes proximity3d's metrics independently: the same normalised meshes and
samples, but SciPy's k-d tree and linear_sum_assignment and Open3D's exact
point-to-triangle distances. Prints both sets and their largest relative difference.

    python3 bench/metrics_crosscheck.py --pred A.obj --gt B.obj

Run `cargo build --release -p proximity3d-bench` first.
"""
import argparse, json, os, subprocess

import numpy as np
import open3d as o3d
import trimesh
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

ap = argparse.ArgumentParser()
ap.add_argument("--pred", default="../shared/corpus/val/ocrtoc_urdf_models/blue_plate.obj")
ap.add_argument("--gt", default="../shared/corpus/val/ocrtoc_urdf_models/green_bowl.obj")
ap.add_argument("--out", default="bench/out")
args = ap.parse_args()
os.makedirs(args.out, exist_ok=True)
r = subprocess.run(["target/release/proximity3d-bench", "metrics", "--mesh", args.pred, "--gt", args.gt, "--out", args.out],
                   check=True, capture_output=True, text=True)
ours = json.loads(r.stdout)
ld = lambda n: np.fromfile(os.path.join(args.out, n + ".f64"), dtype="<f8").reshape(-1, 3)
P, G, PE, GE = ld("pred_points"), ld("gt_points"), ld("pred_emd"), ld("gt_emd")
pm = trimesh.load(os.path.join(args.out, "pred_norm.ply"), process=False)
gm = trimesh.load(os.path.join(args.out, "gt_norm.ply"), process=False)

dpg, _ = cKDTree(G).query(P)
dgp, _ = cKDTree(P).query(G)
cost = np.linalg.norm(PE[:, None, :] - GE[None, :, :], axis=-1)
ri, ci = linear_sum_assignment(cost)
# Meshes were written in f32, so surface distances agree to about 1e-7.
def surface_distance(mesh, pts):
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy().astype(np.float64)
sp = surface_distance(gm, P)
sg = surface_distance(pm, G)
tau = ours["fscore_threshold"]
prec, rec = (sp <= tau).mean(), (sg <= tau).mean()
ref = dict(
    cd_l2=(dpg**2).mean() + (dgp**2).mean(),
    cd_l1=dpg.mean() + dgp.mean(),
    emd=cost[ri, ci].mean(),
    surface_error=0.5 * (sp.mean() + sg.mean()),
    fscore=0.0 if prec + rec == 0 else 2 * prec * rec / (prec + rec),
    hausdorff=max(sp.max(), sg.max()),
    area_error=100 * abs(pm.area - gm.area) / gm.area,
)
rel = {k: abs(ours[k] - v) / max(abs(v), 1e-12) for k, v in ref.items()}
print(json.dumps(dict(pred=args.pred, gt=args.gt, ours={k: ours[k] for k in ref}, reference=ref,
                      max_rel_diff=max(rel.values()), rel_diff=rel)))
