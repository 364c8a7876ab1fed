#!/usr/bin/env python3
"""The three-sensor table: one `proximity3d eval` folder per sensor, on the same
test objects, read from each folder's results.csv and printed as markdown.

    python3 bench/sensor_table.py hemisphere=EVAL_DIR palm=EVAL_DIR elbow=EVAL_DIR \
        [--metric cd_l2] [--subset meshes|procedural|all]

Each SENSOR=… takes a comma-separated list of eval folders (their results.csv)
or CSV files, for a sweep and a refined run kept apart (an eval writes
results.csv for what its own call asked for).

Rows: sensor × method (msa = the network alone, msa+refine, hull); columns: V.
Each cell is the metric's mean over the objects every sensor has a result for
at that (method, V), so the sensors are compared on the same objects; the
object count is printed under the table. Meshes are the corpus objects
(`val__*`), procedural the held-out shapes (`proc_*`).
"""

import argparse
import csv
import os
from collections import defaultdict


def load(paths, metric):
    """{(method, views): {object: value}} from eval folders' results.csv or CSV
    files (comma separated), failures left out."""
    out = defaultdict(dict)
    for path in paths.split(","):
        if os.path.isdir(path):
            path = os.path.join(path, "results.csv")
        with open(path) as f:
            for r in csv.DictReader(f):
                if r.get("error") or not r.get(metric):
                    continue
                out[(r["method"], int(r["views"]))][r["object"]] = float(r[metric])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("evals", nargs="+", help="SENSOR=EVAL_DIR[,EVAL_DIR or CSV ...]")
    ap.add_argument("--metric", default="cd_l2")
    ap.add_argument("--subset", default="meshes", choices=["meshes", "procedural", "all"])
    a = ap.parse_args()
    keep = {
        "meshes": lambda o: o.startswith("val__"),
        "procedural": lambda o: o.startswith("proc_"),
        "all": lambda o: True,
    }[a.subset]
    runs = {}
    for e in a.evals:
        sensor, folder = e.split("=", 1)
        runs[sensor] = load(folder, a.metric)
    keys = set.intersection(*(set(r) for r in runs.values()))
    views = sorted({v for _, v in keys})
    methods = [m for m in ("msa", "msa+refine", "hull") if any(k[0] == m for k in keys)]
    print(f"| sensor | method | " + " | ".join(f"V = {v}" for v in views) + " |")
    print("|---|---|" + "---|" * len(views))
    counts = {}
    for sensor, r in runs.items():
        for m in methods:
            cells = []
            for v in views:
                if (m, v) not in keys:
                    cells.append("")
                    continue
                common = set.intersection(*(set(x[(m, v)]) for x in runs.values()))
                common = sorted(o for o in common if keep(o))
                counts[(m, v)] = len(common)
                vals = [r[(m, v)][o] for o in common]
                cells.append(f"{sum(vals) / len(vals):.4f}" if vals else "")
            print(f"| {sensor} | {m} | " + " | ".join(cells) + " |")
    n = sorted(set(counts.values()))
    print(f"\n{a.metric}, {a.subset}; objects per cell: {', '.join(map(str, n))}")


if __name__ == "__main__":
    main()
