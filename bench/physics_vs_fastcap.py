#!/usr/bin/env python3
"""proximity3d's BEM against FastCap2 on identical panels (BENCHMARKS.md, docs/physics.md).

    pip install fastcap2 numpy
    cargo build --release -p proximity3d -p physics-bench
    python3 bench/physics_vs_fastcap.py [--out bench/out/fastcap]

Cases, each solved by both on the same flat triangles:
- a unit square plate (edge-graded, 1,152 panels);
- two crossing strips, 30 × 1.5 mm, 0.5 mm apart;
- hemisphere site 44's weft and warp, alone and with a grounded 10 mm ball
  5, 10 and 20 mm off the site: the matrix and the ball's ΔC of the pair;
- one whole view (20 strips, 3,200 panels, and a 2,000-panel object) for speed:
  FastCap2 solves each view from scratch (only the 10 driven wefts' columns,
  `skip_conductors`), proximity3d reuses the sensor's and the object's
  factorisations (physics-bench, 64 views).

FastCap2 runs with iteration tolerance 1e-4 (its default, 1e-2, is coarser than the
comparison). fastcap2 2.1's Surface.add_tri forwards to the quad routine, so
Surface._add_tri is used. Prints one JSON object; exits non-zero if a check fails.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import fastcap2 as fc2

EPS0 = 8.8541878128e-12
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "target", "release", "proximity3d")
BENCH = os.path.join(ROOT, "target", "release", "physics-bench")


def read_obj(path):
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            p = line.split()
            if not p:
                continue
            if p[0] == "v":
                v.append(tuple(float(x) for x in p[1:4]))
            elif p[0] == "f":
                f.append(tuple(int(x.split("/")[0]) - 1 for x in p[1:4]))
    return v, f


def fastcap(paths, skip=None, tol=1e-4):
    """The Maxwell matrix (F) of the meshes in `paths`, one conductor each."""
    prob = fc2.Problem(title="proximity3d comparison")
    prob.iter_tol = tol
    for i, path in enumerate(paths):
        v, f = read_obj(path)
        s = fc2.Surface()
        s.name = f"C{i}"
        for a, b, c in f:
            s._add_tri(v[a], v[b], v[c])
        prob.add(s)
    if skip:
        prob.skip_conductors = [f"C{i}" for i in skip]
    t = time.perf_counter()
    m = prob.solve()
    return [list(map(float, r)) for r in m], time.perf_counter() - t


def ours(paths, sheets):
    args = [CLI, "physics", "capacitance", "--json", "--panels", "100000"]
    for p in paths:
        args += ["--mesh", p]
    for s in sheets:
        args += ["--sheet", str(s)]
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    j = json.loads(out)
    return j["capacitance"], j["seconds"]


def worst_entry(a, b):
    """The largest |a_ij − b_ij| / |b_ij| over the entries."""
    return max(abs(x - y) / abs(y) for ra, rb in zip(a, b) for x, y in zip(ra, rb))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "out", "fastcap"))
    ap.add_argument("--views", type=int, default=64)
    a = ap.parse_args()
    subprocess.run([BENCH, "export", a.out], check=True, capture_output=True)
    d = lambda n: os.path.join(a.out, n)
    rows, ok = [], True

    def matrix_case(name, paths, sheets):
        nonlocal ok
        fc, fc_s = fastcap(paths)
        us, us_s = ours(paths, sheets)
        err = worst_entry(us, fc)
        passed = err <= 0.01
        ok &= passed
        rows.append({"case": name, "worst_entry_error": err, "limit": 0.01, "passed": passed,
                     "fastcap_pf": [[x * 1e12 for x in r] for r in fc],
                     "ours_pf": [[x * 1e12 for x in r] for r in us],
                     "fastcap_s": fc_s, "ours_s": us_s})
        return fc, us

    matrix_case("unit plate", [d("plate.obj")], [0])
    matrix_case("two crossing strips", [d("strip_a.obj"), d("strip_b.obj")], [0, 1])
    pair = [d("site_weft.obj"), d("site_warp.obj")]
    fc0, us0 = matrix_case("site 44's weft and warp", pair, [0, 1])
    for gap in [5, 10, 20]:
        fc, us = matrix_case(f"site pair with a ball {gap} mm off", pair + [d(f"ball_{gap}mm.obj")], [0, 1])
        # ΔC of the pair's mutual capacitance (C_01 < 0; the ball makes it less negative).
        dfc, dus = fc[0][1] - fc0[0][1], us[0][1] - us0[0][1]
        err = abs(dus - dfc) / abs(dfc)
        passed = err <= 0.03
        ok &= passed
        rows.append({"case": f"ΔC of the pair, ball {gap} mm off", "fastcap_ff": dfc * 1e15,
                     "ours_ff": dus * 1e15, "error": err, "limit": 0.03, "passed": passed})

    # Speed: one whole view by FastCap2 (the wefts' columns only), against a
    # 64-view scan by reuse.
    view = [d(f"view_strip_{i:02}.obj") for i in range(20)] + [d("view_object.obj")]
    _, fc_view_s = fastcap(view, skip=list(range(10, 21)))
    bench = json.loads(subprocess.run([BENCH, str(a.views), "2000", "0"], check=True,
                                      capture_output=True, text=True).stdout)
    ours_scan = bench["sensor_setup_s"] + bench["object_setup_s"] + a.views * bench["view_s_mean"]
    fc_scan = a.views * fc_view_s
    speed = {"views": a.views, "fastcap_view_s": fc_view_s, "fastcap_scan_s": fc_scan,
             "ours_view_s": bench["view_s_mean"], "ours_setup_s": bench["sensor_setup_s"] + bench["object_setup_s"],
             "ours_scan_s": ours_scan, "speedup": fc_scan / ours_scan, "target": 5.0,
             "passed": fc_scan / ours_scan >= 5.0,
             "panels": bench["electrode_panels"] + bench["object_panels"]}
    print(json.dumps({"rows": rows, "speed": speed, "passed": ok}, indent=1))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
