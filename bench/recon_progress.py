"""Validation CD against samples seen, for reconstructor training runs.

    python3 bench/recon_progress.py OUT.png RUN_DIR[=label] [RUN_DIR[=label] ...]
        [--snapshot MODEL_DIR:EVAL_DIR[=label] ...] [--parent MODEL_DIR ...]
        [--point label:SAMPLES:CD ...] [--batch 8]

Reads each run's history (`checkpoint/state.json`, written by `proximity3d train
recon`): at every validation, the decoder's Chamfer term on the validation batches
(`val[].chamfer`, CD-L2² through the frozen decoder), and the training batch size
from `config.toml`. Plots CD against samples seen (step × batch), one line per
run, so that one can see whether more compute would still pay (docs/recon.md).

That curve is noisy: a few validation batches. `--snapshot` adds a second panel
with the evaluated CD-L2² of exported snapshots (`train recon --export` into
MODEL_DIR, then `eval --views 64` into EVAL_DIR): the network-alone row at V = 64
of EVAL_DIR/summary.json, at training.steps × --batch samples (from
MODEL_DIR/model.toml). A model trained with `--init-from` counts its parent's
samples too: its `initialised_from` hash is looked up among the snapshots' and
the `--parent` models' weights, recursively (a parent that is not given is an
error, not a silent zero). `--point` adds a recorded value (a run whose folder is
gone, from docs/recon.md's tables) to that panel. Snapshots and points with the
same label are joined by a line. Prints the points as JSON lines too.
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


def model_toml(model: Path):
    return tomllib.loads((model / "model.toml").read_text())


def cumulative_steps(m: dict, by_sha: dict) -> int:
    """Steps of the model `m` (its model.toml) plus those of the models it was
    initialised from."""
    model = m["path"]
    steps = m["training"]["steps"]
    parent = m.get("initialised_from")
    seen = {m["weights_sha256"]}
    while parent:
        if parent not in by_sha:
            sys.exit(f"{model}: initialised from weights {parent[:12]}…, which no --snapshot or --parent names")
        if parent in seen:
            sys.exit(f"{model}: its initialised_from chain loops")
        seen.add(parent)
        p = by_sha[parent]
        steps += p["training"]["steps"]
        parent = p.get("initialised_from")
    return steps


def snapshot(arg: str, batch: int, models: dict, by_sha: dict):
    spec, _, label = arg.partition("=")
    model, _, ev = spec.partition(":")
    steps = cumulative_steps(models[Path(model)], by_sha)
    summary = json.loads((Path(ev) / "summary.json").read_text())
    row = next(
        r for r in summary["rows"] if r["views"] == 64 and "+" not in r["method"] and r["method"] != "hull"
    )
    return label or "snapshots", steps * batch, row["cd_l2"]


def main():
    args = sys.argv[1:]

    def take(flag):
        got = []
        while flag in args:
            i = args.index(flag)
            got.append(args[i + 1])
            del args[i : i + 2]
        return got

    batch = int((take("--batch") or [8])[-1])
    snaps = take("--snapshot")
    parents = take("--parent")
    points = []
    for p in take("--point"):
        label, samples, cd = p.rsplit(":", 2)
        points.append((label, int(samples), float(cd)))
    models = {}
    for m in [s.partition("=")[0].partition(":")[0] for s in snaps] + parents:
        models[Path(m)] = model_toml(Path(m)) | {"path": Path(m)}
    by_sha = {t["weights_sha256"]: t for t in models.values()}
    second = bool(snaps or points)
    if len(args) < 2 and not (args and second):
        sys.exit(__doc__)
    out = Path(args[0])
    runs = args[1:]
    panels = int(bool(runs)) + int(second)
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 4.0), dpi=120, squeeze=False)
    axes = list(axes[0])
    if runs:
        ax = axes.pop(0)
        for arg in runs:
            path, _, label = arg.partition("=")
            run = Path(path)
            hist = load(run)
            label = label or run.name
            for samples, cd, total in hist:
                print(json.dumps({"run": label, "samples": samples, "val_cd": cd, "val_loss": total}))
            if hist:
                ax.plot([p[0] for p in hist], [p[1] for p in hist], marker="o", label=label)
        ax.set_xlabel("samples seen")
        ax.set_ylabel("validation Chamfer term through the decoder")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    if second:
        bx = axes[0]
        series = {}
        for arg in snaps:
            label, samples, cd = snapshot(arg, batch, models, by_sha)
            print(json.dumps({"snapshot": label, "samples": samples, "cd_l2": cd}))
            series.setdefault(label, []).append((samples, cd))
        for label, samples, cd in points:
            print(json.dumps({"recorded": label, "samples": samples, "cd_l2": cd}))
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
