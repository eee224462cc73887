#!/bin/sh
# Reproduces models/default and models/baseline-synthetic-only from nothing: simulated training data,
# the tracking VAE (eq. 9) and the synthetic-only baseline, their packages (the default with an int8
# encoder calibrated on real frames), and the evaluation on a fresh real recording. models/README.md
# quotes what it printed. Usage: scripts/train-default-model.sh [OUT]   (default build/default-model)
#
# Training data seeds (no evaluation may reuse them): identities 0-5; synthetic seeds 1000-1005,
# real seeds 2000-2005 (slip drawn from the seed). Evaluation: identity 9, seed 3000.
set -eu
OUT=${1:-build/default-model}
HM=${HMDTRACK:-.venv/bin/hmdtrack}
STEPS=${STEPS:-6000}
BASELINE_STEPS=${BASELINE_STEPS:-3000}
mkdir -p "$OUT/data"
start=$(date +%s)
for k in 0 1 2 3 4 5; do
  [ -d "$OUT/data/syn$k" ] || $HM simulate --out "$OUT/data/syn$k" --domain synthetic --frames 1200 \
    --seed $((1000 + k)) --identity $k --size 128x128 --quiet
  [ -d "$OUT/data/real$k" ] || $HM simulate --out "$OUT/data/real$k" --domain real --frames 1200 \
    --seed $((2000 + k)) --identity $k --size 128x128 --quiet
done
[ -d "$OUT/data/eval-real" ] || $HM simulate --out "$OUT/data/eval-real" --domain real --frames 600 \
  --seed 3000 --identity 9 --size 128x128 --quiet
echo "data: $(( $(date +%s) - start )) s" >&2
SYN="$OUT/data/syn0 $OUT/data/syn1 $OUT/data/syn2 $OUT/data/syn3 $OUT/data/syn4 $OUT/data/syn5"
REAL="$OUT/data/real0 $OUT/data/real1 $OUT/data/real2 $OUT/data/real3 $OUT/data/real4 $OUT/data/real5"
# shellcheck disable=SC2086
$HM train --real $REAL --synthetic $SYN --out "$OUT/vae" --steps "$STEPS" --batch 32 --lr 3e-4 --seed 0 \
  --decoder-width 64 --checkpoint-every 500 --resume --quiet
# shellcheck disable=SC2086
$HM train --baseline --synthetic $SYN --out "$OUT/baseline" --steps "$BASELINE_STEPS" --batch 32 --lr 3e-4 \
  --seed 0 --checkpoint-every 500 --resume --quiet
echo "training: $(( $(date +%s) - start )) s" >&2
rm -rf "$OUT/default" "$OUT/baseline-synthetic-only"
$HM export "$OUT/vae/checkpoint.pt" --out "$OUT/default" --name default --int8 \
  --calibration-recording "$OUT/data/real0"
$HM export "$OUT/baseline/checkpoint.pt" --out "$OUT/baseline-synthetic-only" --name baseline-synthetic-only
$HM eval --model "$OUT/default" --model "$OUT/baseline-synthetic-only" --int8 --recording "$OUT/data/eval-real" --json
echo "total: $(( $(date +%s) - start )) s" >&2
