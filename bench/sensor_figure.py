#!/usr/bin/env python3
"""The paper's three-sensor figure: a hand-like shape, a cube and a ring, each
scanned in 64 simulated views by each sensor and reconstructed by that sensor's
bundled model (models/recon-SENSOR), drawn in one picture with the ground truth.

    python3 bench/sensor_figure.py [--bin target/release/proximity3d] [--out out/sensors]

Writes OUT/sensors.png (rows: objects; columns: truth, then one sensor each,
captioned with CD-L2²) and OUT/sensors.json (every cell's metrics, and the
hull's), and prints a markdown table. Only `proximity3d demo` and
`proximity3d render grid` do the work; this script strings them together.
The demo's default refinement is on, so the cells show what a user gets. A
sensor without a bundled model shows the demo's note and the hull only, until
models/recon-palm and models/recon-elbow are trained.
"""

import argparse
import json
import os
import subprocess

OBJECTS = [("hand", 3, "hand-like"), ("box", 110, "cube"), ("ring", 1, "ring")]
SENSORS = ["hemisphere", "palm", "elbow"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", default="target/release/proximity3d")
    ap.add_argument("--out", default="out/sensors")
    ap.add_argument("--views", type=int, default=64)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    results, rows = {}, []
    for family, seed, label in OBJECTS:
        row = None
        for sensor in SENSORS:
            d = os.path.join(a.out, f"{family}-{sensor}")
            out = subprocess.run(
                [a.bin, "demo", "--family", family, "--seed", str(seed),
                 "--sensor", sensor, "--views", str(a.views), "--out", d, "--json"],
                check=True, capture_output=True, text=True).stdout
            m = json.loads(out)
            results[f"{label}/{sensor}"] = m
            if row is None:
                row = [f"{os.path.join(d, 'object.ply')}={label} (truth)"]
            cd = m["reconstruction"]["cd_l2"] if m["reconstruction"] else float("nan")
            row.append(f"{os.path.join(d, 'reconstruction.ply')}={sensor}: CD {cd:.4f}")
        rows.append(",".join(row))
    png = os.path.join(a.out, "sensors.png")
    args = [a.bin, "render", "grid", "--size", "300", "--out", png]
    for r in rows:
        args += ["--row", r]
    subprocess.run(args, check=True, capture_output=True)
    with open(os.path.join(a.out, "sensors.json"), "w") as f:
        json.dump(results, f, indent=1)
    print("| object | " + " | ".join(SENSORS) + " |")
    print("|---|" + "---|" * len(SENSORS))
    for _, _, label in OBJECTS:
        cells = []
        for s in SENSORS:
            m = results[f"{label}/{s}"]
            net = m["reconstruction"]["cd_l2"] if m["reconstruction"] else float("nan")
            cells.append(f"{net:.4f} (hull {m['hull']['cd_l2']:.4f})")
        print(f"| {label} | " + " | ".join(cells) + " |")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
