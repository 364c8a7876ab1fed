#!/usr/bin/env python3
"""How much of the true object lies outside the proximity hull's enclosure.

The hull (crates/sim/src/hull.rs) treats everything outside the scan's
enclosure (grown by --grow, 0 by default as in the hull) as free: the convex hull of every site at every view and of each
felt site's reach, site + d_max * normal. This measures, on a built dataset, the
fraction of each test object's mesh vertices that lie outside it, for V random
views (not the eval's subsets), and how far outside it the workspace's nearest
corner is (positive: the enclosure cuts the corners off).

    pip install numpy scipy trimesh safetensors
    python3 bench/enclosure.py DATASET [DATASET ...] [--objects 12] [--grow 0]
"""

import argparse
import glob
import json
import os
import tomllib

import numpy as np
import trimesh
from safetensors.numpy import load_file
from scipy.spatial import ConvexHull


def test_objects(data, limit):
    with open(os.path.join(data, "dataset.toml"), "rb") as f:
        toml = tomllib.load(f)
    names = [o["id"] for o in toml.get("objects", []) if o.get("split") == "test"]
    if not names:  # fall back on the file names
        names = [os.path.basename(p)[:-12] for p in glob.glob(f"{data}/objects/*.safetensors")]
    return sorted(names)[:limit]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--objects", type=int, default=12)
    ap.add_argument("--grow", type=float, default=0.0, help="metres (the hull's default)")
    ap.add_argument("--d-max", type=float, default=0.03)
    ap.add_argument("--half", type=float, default=0.07, help="the workspace's half side (m)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * args.half
    for data in args.datasets:
        s = json.load(open(os.path.join(data, "sensor.json")))
        sites = np.array(s["sites"], float)
        normals = np.array(s["frames"], float)[:, :, 2]
        names = test_objects(data, args.objects)
        for v in (4, 8, 16, 64):
            out, corner = [], []
            for name in names:
                d = load_file(f"{data}/objects/{name}.safetensors")
                poses, fields = d["poses"].astype(float), d["fields"]
                mesh = trimesh.load(f"{data}/objects/{name}.ply")
                pts = []
                for k in rng.choice(len(poses), v, replace=False):
                    r, t = poses[k, :, :3], poses[k, :, 3]
                    w, n = sites @ r.T + t, normals @ r.T
                    pts += [w, (w + args.d_max * n)[fields[k] > 0]]
                eq = ConvexHull(np.concatenate(pts)).equations  # n . x + d <= 0 inside
                out.append(((mesh.vertices @ eq[:, :3].T + eq[:, 3]).max(1) > args.grow).mean())
                corner.append((corners @ eq[:, :3].T + eq[:, 3]).max(1).min())
            print(
                f"{data} V={v}: {len(names)} objects, vertices outside: mean {np.mean(out):.4f} "
                f"max {np.max(out):.4f}; nearest corner {np.min(corner) * 1e3:+.0f} mm outside"
            )


if __name__ == "__main__":
    main()
