#!/bin/bash
# The sim-to-real table of docs/results.md ("Sim-to-real on the bench-sensor
# stand-in"): reconstructors trained on the prior's fields g and on surrogate
# fields, both tested on the stand-in's fields of the 43 corpus val meshes.
#
#     bench/sim_to_real.sh CORPUS OUT [PROXIMITY3D]
#
# CORPUS is the corpus folder (with train/ and val/), OUT the folder the sets and
# runs go into, PROXIMITY3D the binary (default: target/release/proximity3d).
# OUT/standin-finetune must exist (bench/standin_sets.sh CORPUS OUT): it is the
# test-time calibration of the stand-in's fields into g's units.
#   OUT/standin-test43  the 43 corpus val meshes through the stand-in, 64 views;
#   OUT/data-thin-sur   the bundled model's stage-3 plan (docs/recon.md,
#                       data-thin: 802 train and 40 val objects, 512 views),
#                       fields drawn by models/surrogate-standin-distilled;
#   OUT/recon-sur       models/recon-hemisphere trained STEPS more steps
#                       (default 600) with its own config on those fields,
#                       mapped into g's units (train recon --calibrate-on);
#   OUT/s2r-g-raw, OUT/s2r-g-cal, OUT/s2r-sur  the evals at V = 64.
# Rerun to resume: the builds skip built objects, the training resumes from its
# checkpoint, the evals reuse their results. THREADS (default 2) per command.
set -euo pipefail
if [ $# -lt 2 ]; then
    echo "usage: $0 CORPUS OUT [PROXIMITY3D]" >&2
    exit 2
fi
corpus=$1
out=$2
p3d="${3:-target/release/proximity3d} --threads ${THREADS:-2}"
steps=${STEPS:-600}
[ -d "$corpus/train" ] && [ -d "$corpus/val" ] || { echo "$corpus: no train/ and val/ folders" >&2; exit 1; }
[ -f "$out/standin-finetune/dataset.toml" ] || { echo "$out/standin-finetune: build it first (bench/standin_sets.sh)" >&2; exit 1; }
cal=$out/standin-finetune
$p3d dataset build --meshes "$corpus/val:test" --views 64 --response bench-stand-in --out "$out/standin-test43"
$p3d dataset build --meshes "$corpus/train:train" --meshes "$corpus/val:test" --procedural 300 \
    --procedural-val 0.1 --procedural-test 0.1 --views 512 \
    --procedural-train thin_part:200 --procedural-train concave:100 --splits train,val \
    --response surrogate --surrogate models/surrogate-standin-distilled --out "$out/data-thin-sur"
$p3d train recon --data "$out/data-thin-sur" --calibrate-on "$out/data-thin-sur" \
    --config models/recon-hemisphere/config.toml --init-from models/recon-hemisphere \
    --steps "$steps" --out "$out/recon-sur"
test43=$out/standin-test43
$p3d eval --data "$test43" --views 64 --model models/recon-hemisphere --refine 0 --baseline hull --out "$out/s2r-g-raw"
$p3d eval --data "$test43" --views 64 --model models/recon-hemisphere --baseline hull --calibrate-on "$cal" --out "$out/s2r-g-cal"
$p3d eval --data "$test43" --views 64 --model "$out/recon-sur" --calibrate-on "$cal" --out "$out/s2r-sur"
