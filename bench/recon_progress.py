"""Validation CD against samples seen, for reconstructor training runs.

    python3 bench/recon_progress.py OUT.png RUN_DIR[=label] [RUN_DIR[=label] ...]

Reads each run's history (`checkpoint/state.json`, written by `proximity3d train
recon`): at every validation, the decoder's Chamfer term on the validation batches
(`val[].chamfer`, CD-L2² through the frozen decoder), and the training batch size
from `config.toml`. Plots CD against samples seen (step × batch), one line per
run, so that one can see whether more compute would still pay (docs/recon.md).
Prints the points as JSON lines too.
"""

import json
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load(run: Path):
    state = json.loads((run / "checkpoint" / "state.json").read_text())
    cfg = tomllib.loads((run / "config.toml").read_text())
    batch = cfg["train"]["batch"]
    return [(v["step"] * batch, v["chamfer"], v["total"]) for v in state["val"]]


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = Path(sys.argv[1])
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for arg in sys.argv[2:]:
        path, _, label = arg.partition("=")
        run = Path(path)
        points = load(run)
        label = label or run.name
        for samples, cd, total in points:
            print(json.dumps({"run": label, "samples": samples, "val_cd": cd, "val_loss": total}))
        if points:
            ax.plot([p[0] for p in points], [p[1] for p in points], marker="o", label=label)
    ax.set_xlabel("samples seen")
    ax.set_ylabel("validation CD-L2² through the decoder")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main()
