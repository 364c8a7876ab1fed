#!/usr/bin/env python3
"""Ray throughput: proximity3d's BVH (and obvhs, parry3d) against Embree, through
Open3D's RaycastingScene (Embree 4, 2 threads) and embreex (Embree, 1 thread), on
the same short incoherent rays (origins 0.5–10 mm off the surface, uniform
directions, at most 30 mm), in one run. Checks that hit distances agree.

    python3 bench/rays_vs_embree.py [--mesh MESH] [--rays 1000000] [--threads 2]

Run `cargo build --release -p proximity3d-bench` first.
"""
import argparse, json, os, subprocess, sys, time

import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("--mesh", default="../shared/corpus/val/ocrtoc_urdf_models/green_bowl.obj")
ap.add_argument("--rays", type=int, default=1_000_000)
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--repeats", type=int, default=5)
ap.add_argument("--out", default="bench/out")
args = ap.parse_args()
TMAX = 0.03

r = subprocess.run(["target/release/proximity3d-bench", "rays", "--mesh", args.mesh, "--rays", str(args.rays),
                    "--threads", str(args.threads), "--out", args.out, "--repeats", str(args.repeats)],
                   check=True, capture_output=True, text=True)
ours = json.loads(r.stdout)
rd = lambda name, dt: np.fromfile(os.path.join(args.out, name), dtype=dt)
o = rd("ray_origins.f32", "<f4").reshape(-1, 3)
d = rd("ray_dirs.f32", "<f4").reshape(-1, 3)
dist = rd("ray_dist_ours.f32", "<f4")
V = rd("mesh_vertices.f32", "<f4").reshape(-1, 3)
F = rd("mesh_faces.u32", "<u4").reshape(-1, 3)
n = len(o)

def best(fn):
    t_best, out = float("inf"), None
    for _ in range(args.repeats):
        t = time.perf_counter(); out = fn(); t_best = min(t_best, time.perf_counter() - t)
    return t_best, out

res = dict(mesh=args.mesh, faces=int(len(F)), rays=n, threads=args.threads, tmax=TMAX, hits=ours["hits"],
           ours=ours["ours"], obvhs_cwbvh=ours["obvhs_cwbvh"], parry3d=ours["parry3d"])

import open3d as o3d  # noqa: E402
scene = o3d.t.geometry.RaycastingScene()
scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(F))
rays = o3d.core.Tensor(np.hstack([o, d]).astype(np.float32))
scene.cast_rays(rays, nthreads=args.threads)  # build the BVH before timing
t, hit = best(lambda: scene.cast_rays(rays, nthreads=args.threads)["t_hit"].numpy())
e = np.minimum(hit, TMAX)
diff = np.abs(e - dist)
res["open3d_embree"] = dict(trace_s=t, mrays_per_s=n / t / 1e6, max_abs_diff_vs_ours=float(diff.max()),
                            rays_over_1e5=int((diff > 1e-5).sum()))

try:
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh
    sc = rtcs.EmbreeScene()
    TriangleMesh(sc, V[F].astype(np.float32))
    def run():
        return sc.run(o, d, query="DISTANCE")
    t, dd = best(run)
    dd = np.minimum(np.asarray(dd, dtype=np.float32), TMAX)
    diff = np.abs(dd - dist)
    res["embreex_1thread"] = dict(trace_s=t, mrays_per_s=n / t / 1e6, max_abs_diff_vs_ours=float(diff.max()),
                                  rays_over_1e5=int((diff > 1e-5).sum()))
except ImportError:
    pass

res["ratio_ours_vs_embree"] = res["ours"]["mrays_per_s"] / res["open3d_embree"]["mrays_per_s"]
print(json.dumps(res))
