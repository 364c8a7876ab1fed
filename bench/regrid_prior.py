"""A copy of a dataset whose scans' prior fields g are ray-cast again at another d_max,
at the same poses (docs/surrogate.md, "What limits the fine-tune"). The fields C, the
capacitances and the meshes are copied as they are; dataset.toml and every scans file
record the new d_max, and the objects' sha256 records are rewritten, so
`dataset verify` passes and `train surrogate` and `compare-fields` read the copy as
a dataset built at that d_max. It also checks that g at the dataset's own d_max,
ray-cast again at the stored (f32) poses, matches the stored g.

usage: python3 bench/regrid_prior.py SRC DST D_MAX [P3D]
(P3D: the proximity3d binary, default target/release/proximity3d)"""
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file, save_file


def main():
    if len(sys.argv) not in (4, 5):
        sys.exit(__doc__)
    src, dst, d_max = sys.argv[1], sys.argv[2], float(sys.argv[3])
    p3d = sys.argv[4] if len(sys.argv) == 5 else "target/release/proximity3d"
    text = open(os.path.join(src, "dataset.toml")).read()
    prior = tomllib.loads(text)["prior"]
    new = re.sub(r"(\[prior\][^\[]*?d_max = )[0-9.e-]+", lambda m: m.group(1) + repr(d_max), text, count=1)
    assert tomllib.loads(new)["prior"]["d_max"] == d_max, "could not rewrite [prior] d_max"
    os.makedirs(os.path.join(dst, "objects"), exist_ok=True)
    shutil.copy(os.path.join(src, "sensor.json"), dst)
    tmp = os.path.join(dst, "regrid.tmp")
    os.makedirs(tmp, exist_ok=True)
    worst = 0.0
    names = sorted(f for f in os.listdir(os.path.join(src, "objects")) if f.endswith(".safetensors"))
    for f in names:
        oid = f[: -len(".safetensors")]
        scans, mesh = os.path.join(src, "objects", f), os.path.join(src, "objects", oid + ".ply")
        with safe_open(scans, "np") as h:
            meta = h.metadata()
        d = load_file(scans)
        poses = [{"rotation": p[:, :3].tolist(), "translation": p[:, 3].tolist()}
                 for p in d["poses"].astype(np.float64)]
        with open(os.path.join(tmp, "poses.json"), "w") as out:
            json.dump(poses, out)

        def ray_cast(dm):
            out = os.path.join(tmp, "g.safetensors")
            subprocess.run([p3d, "--threads", "1", "simulate", "--mesh", mesh, "--no-normalize",
                            "--poses", os.path.join(tmp, "poses.json"), "--k", str(prior["k"]),
                            "--direction-seed", str(prior["direction_seed"]), "--d-max", str(dm),
                            "--out", out], check=True, stdout=subprocess.DEVNULL)
            return load_file(out)["fields"]

        worst = max(worst, float(np.abs(ray_cast(prior["d_max"]) - d["prior_fields"]).max()))
        d["prior_fields"] = ray_cast(d_max).astype(np.float32)
        meta["prior"] = json.dumps({**prior, "d_max": d_max}, separators=(",", ":"))
        save_file(d, os.path.join(dst, "objects", f), metadata=meta)
        shutil.copy(mesh, os.path.join(dst, "objects"))
        with open(os.path.join(dst, "objects", oid + ".sha256"), "w") as rec:
            for name in (f, oid + ".ply"):
                digest = hashlib.sha256(open(os.path.join(dst, "objects", name), "rb").read()).hexdigest()
                rec.write(f"{digest}  {name}\n")
    with open(os.path.join(dst, "dataset.toml"), "w") as out:
        out.write(new)
    shutil.rmtree(tmp)
    print(f"{len(names)} objects; g at d_max = {prior['d_max']} ray-cast again at the stored poses "
          f"differs from the stored g by at most {worst:.2g}")


if __name__ == "__main__":
    main()
