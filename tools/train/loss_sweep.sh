#!/bin/bash
# Loss-weight sweep on a validation split (docs/training.md, "Loss weights").
# Every configuration starts from the same weights, sees the same samples (seed 4)
# under the same schedule; only TV lambda and the joint boost differ. Each is then
# evaluated with `densebody eval` on data/val: the train split's clips at a seed no
# training round uses (900001), so held-out samples of the training distribution.
#
#   tools/train/loss_sweep.sh [BINARY] [INIT_WEIGHTS]
# Results: runs/sweep/NAME/eval.json; a finished configuration is skipped on re-run.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=${1:-target/release/densebody}
INIT=${2:-assets/weights/densebody_default.safetensors}
STEPS=${STEPS:-150}
if [ ! -f data/val/index.json ]; then
  "$B" synth -o data/val --count 200 --seed 900001 --split train --resolution 128
fi
mkdir -p runs/sweep
for cfg in "base 0.1 1.0" "tv0 0.0 1.0" "jb0 0.1 0.0" "tv03jb3 0.3 3.0"; do
  set -- $cfg
  name=$1 tv=$2 jb=$3
  [ -f "runs/sweep/$name/eval.json" ] && continue
  "$B" -v train --on-the-fly --init "$INIT" \
    --out "runs/sweep/$name/final.safetensors" --run-dir "runs/sweep/$name" \
    --steps "$STEPS" --warmup 10 --lr 3e-4 --final-lr-fraction 0.05 --batch 16 \
    --resolution 128 --eval-every 0 --eval-samples 8 --checkpoint-secs 600 --seed 4 \
    --tv-lambda "$tv" --joint-boost "$jb" > "runs/sweep/$name.log" 2>&1
  "$B" eval --data data/val --weights "runs/sweep/$name/final.safetensors" --json \
    > "runs/sweep/$name/eval.tmp" && mv "runs/sweep/$name/eval.tmp" "runs/sweep/$name/eval.json"
done
for f in runs/sweep/*/eval.json; do
  python3 -c "import json,sys; d=json.load(open(sys.argv[1])); f=d['fitted']; print(sys.argv[1], 'surface %.1f mpjpe %.1f pa %.1f | fitted %.1f %.1f' % (d['surface_error_mm'], d['mpjpe_mm'], d['pa_mpjpe_mm'], f['surface_error_mm'], f['mpjpe_mm']))" "$f"
done
