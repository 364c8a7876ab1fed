"""Validation CD against samples seen, for reconstructor training runs.

    python3 bench/recon_progress.py OUT.png RUN_DIR[=label] [RUN_DIR[=label] ...]
        [--snapshot MODEL_DIR:EVAL_DIR[=label] ...] [--batch 8]

Reads each run's history (`checkpoint/state.json`, written by `proximity3d train
recon`): at every validation, the decoder's Chamfer term on the validation batches
(`val[].chamfer`, CD-L2² through the frozen decoder), and the training batch size
from `config.toml`. Plots CD against samples seen (step × batch), one line per
run, so that one can see whether more compute would still pay (docs/recon.md).

That curve is noisy: a few validation batches. `--snapshot` adds a second panel
with the evaluated CD-L2² of exported snapshots (`train recon --export` into
MODEL_DIR, then `eval --views 64` into EVAL_DIR): the network-alone row at V = 64
of EVAL_DIR/summary.json, at training.steps × --batch samples (from
MODEL_DIR/model.toml). Snapshots with the same label are joined by a line.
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


def snapshot(arg: str, batch: int):
    spec, _, label = arg.partition("=")
    model, _, ev = spec.partition(":")
    steps = tomllib.loads((Path(model) / "model.toml").read_text())["training"]["steps"]
    summary = json.loads((Path(ev) / "summary.json").read_text())
    row = next(
        r for r in summary["rows"] if r["views"] == 64 and "+" not in r["method"] and r["method"] != "hull"
    )
    return label or "snapshots", steps * batch, row["cd_l2"]


def main():
    args = sys.argv[1:]
    batch = 8
    if "--batch" in args:
        i = args.index("--batch")
        batch = int(args[i + 1])
        del args[i : i + 2]
    snaps = []
    while "--snapshot" in args:
        i = args.index("--snapshot")
        snaps.append(args[i + 1])
        del args[i : i + 2]
    if len(args) < 2 and not (args and snaps):
        sys.exit(__doc__)
    out = Path(args[0])
    fig, axes = plt.subplots(1, 2 if snaps else 1, figsize=(11 if snaps else 6.4, 4.0), dpi=120)
    ax = axes[0] if snaps else axes
    for arg in args[1:]:
        path, _, label = arg.partition("=")
        run = Path(path)
        points = load(run)
        label = label or run.name
        for samples, cd, total in points:
            print(json.dumps({"run": label, "samples": samples, "val_cd": cd, "val_loss": total}))
        if points:
            ax.plot([p[0] for p in points], [p[1] for p in points], marker="o", label=label)
    ax.set_xlabel("samples seen")
    ax.set_ylabel("validation Chamfer term through the decoder")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    if args[1:]:
        ax.legend()
    if snaps:
        bx = axes[1]
        series = {}
        for arg in snaps:
            label, samples, cd = snapshot(arg, batch)
            print(json.dumps({"snapshot": label, "samples": samples, "cd_l2": cd}))
            series.setdefault(label, []).append((samples, cd))
        for label, pts in series.items():
            pts.sort()
            bx.plot([p[0] for p in pts], [p[1] for p in pts], marker="s", label=label)
        bx.set_xlabel("samples seen")
        bx.set_ylabel("evaluated CD-L2², V = 64, network alone")
        bx.grid(True, alpha=0.3)
        bx.legend()
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main()
