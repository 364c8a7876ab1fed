#!/bin/bash
# The bench-sensor stand-in sets of Table 2 (docs/surrogate.md, "Table 2 on the
# bench-sensor stand-in"), built from the corpus:
#
#     bench/standin_sets.sh CORPUS OUT [PROXIMITY3D]
#
# CORPUS is the corpus folder (with train/ and val/), OUT the folder the sets go
# into, PROXIMITY3D the binary (default: target/release/proximity3d).
#   OUT/standin-meshes   the meshes: every 9th corpus train mesh by sorted path
#                        (the first 25 to train/, the next 3 to val/) and every
#                        5th corpus val mesh (the first 8 to test/), copied with
#                        their folders;
#   OUT/standin-finetune the fine-tuning set: 25 train and 3 val objects, 512 views;
#   OUT/standin-test     the 8 held-out test objects, 128 views;
#   OUT/standin-test-physics the same objects and poses by physics (the physics row).
# One thread each, about 5 + 5 + 45 min on this project's machine. Rerun to resume.
set -euo pipefail
if [ $# -lt 2 ]; then
    echo "usage: $0 CORPUS OUT [PROXIMITY3D]" >&2
    exit 2
fi
corpus=$1
out=$2
p3d=${3:-target/release/proximity3d}
[ -d "$corpus/train" ] && [ -d "$corpus/val" ] || { echo "$corpus: no train/ and val/ folders" >&2; exit 1; }
meshes=$out/standin-meshes
mkdir -p "$meshes"
copy() { # copy SPLIT_IN SPLIT_OUT: the mesh paths on stdin, relative to CORPUS/SPLIT_IN
    while read -r f; do
        mkdir -p "$meshes/$2/$(dirname "$f")"
        cp "$corpus/$1/$f" "$meshes/$2/$f"
    done
}
train=$(cd "$corpus/train" && find . -type f -name '*.obj' | sed 's|^\./||' | LC_ALL=C sort | awk 'NR % 9 == 1' | head -28)
[ "$(echo "$train" | wc -l)" -eq 28 ] || { echo "$corpus/train: fewer than 28 meshes to pick" >&2; exit 1; }
echo "$train" | head -25 | copy train train
echo "$train" | tail -3 | copy train val
(cd "$corpus/val" && find . -type f -name '*.obj' | sed 's|^\./||' | LC_ALL=C sort | awk 'NR % 5 == 1' | head -8) | copy val test
"$p3d" --threads 1 dataset build --meshes "$meshes/test:test" --views 128 --response bench-stand-in --out "$out/standin-test"
"$p3d" --threads 1 dataset build --meshes "$meshes/test:test" --views 128 --response physics --out "$out/standin-test-physics"
"$p3d" --threads 1 dataset build --meshes "$meshes/train:train" --meshes "$meshes/val:val" --views 512 \
    --response bench-stand-in --out "$out/standin-finetune"
