#!/bin/sh
# Reproduces models/default and models/baseline-synthetic-only from nothing: simulated training data,
# the tracking VAE (eq. 9) and the synthetic-only baseline, their packages (the default with an int8
# encoder calibrated on real frames), and the evaluation on a fresh real recording. models/README.md
# quotes what it printed. Usage: scripts/train-default-model.sh [OUT]   (default build/default-model)
#
# Training data (no evaluation may reuse these seeds or identities): identities 10-49, one synthetic
# and one real recording each, 200 frames at 10 Hz (20 s of expressions; slip drawn from the seed):
# synthetic seeds 1110-1149, real seeds 2110-2149; and identities 50-169 the same way with 100 frames
# at 5 Hz (20 s each): synthetic seeds 1150-1269, real seeds 2150-2269. The synthetic recordings' three
# headset cameras are lit by the headset's LEDs (`--headset-light mouth eye_left eye_right`): the
# headset's light is where a synthetic-trained encoder lost most of real frames, at the mouth above all
# (models/README.md, sessions 16 and 17). Many people for a short while each: with six people the
# encoder learnt those six faces and missed a seventh, and 160 sessions read an unseen person's real
# frames better than 40 (models/README.md, session 12). Evaluation: identity 9,
# seed 3000 (the recording), and identities 5-8, seeds 3005-3008 — one person decides little
# (models/README.md, session 6) — 600 real frames at 15 Hz each. Every recording opens with a neutral hold of
# one second (`--neutral-hold 1`: the face at rest, looking straight ahead), the eyes' session reference.
set -eu
OUT=${1:-build/default-model}
HM=${HMDTRACK:-.venv/bin/hmdtrack}
# 12,000 steps each (6,000 until session 23): twice the steps read real frames of unseen people 0.02 better
# over two seeds (the synthetic twins 0.035), and the VAE's 12,000 take about 35 minutes of the 60
# (models/README.md, session 23). The baseline gets as many: it runs beside the VAE and costs no time.
STEPS=${STEPS:-12000}
BASELINE_STEPS=${BASELINE_STEPS:-12000}
WIDTH=${WIDTH:-16}
JOBS=${JOBS:-$(nproc)}
MORE_EVAL="5 6 7 8"  # identities evaluated beside identity 9 (seeds 3005-3008)
mkdir -p "$OUT/data"
start=$(date +%s)
{
  for k in $(seq 10 49); do
    echo "$OUT/data/syn-hl$k --domain synthetic --headset-light mouth eye_left eye_right --seed $((1100 + k)) --identity $k --frames 200 --fps 10"
    echo "$OUT/data/real$k --domain real --seed $((2100 + k)) --identity $k --frames 200 --fps 10"
  done
  for k in $(seq 50 169); do
    echo "$OUT/data/syn-hl$k --domain synthetic --headset-light mouth eye_left eye_right --seed $((1100 + k)) --identity $k --frames 100 --fps 5"
    echo "$OUT/data/real$k --domain real --seed $((2100 + k)) --identity $k --frames 100 --fps 5"
  done
  echo "$OUT/data/eval-real --domain real --seed 3000 --identity 9 --frames 600 --fps 15"
  for k in $MORE_EVAL; do
    echo "$OUT/data/eval-real$k --domain real --seed $((3000 + k)) --identity $k --frames 600 --fps 15"
  done
} | while read -r dir args; do
  # One process per recording, $JOBS at a time; a recording is complete once it has its final name.
  [ -d "$dir" ] || echo "$dir $args"
done | xargs -r -P "$JOBS" -L 1 sh -c 'rm -rf "$0.tmp" && '"$HM"' simulate --out "$0.tmp" "$@" --size 128x128 \
  --neutral-hold 1 --workers 1 --quiet >/dev/null && mv "$0.tmp" "$0"'
echo "data: $(( $(date +%s) - start )) s" >&2
SYN=$(for k in $(seq 10 169); do printf '%s ' "$OUT/data/syn-hl$k"; done)
REAL=$(for k in $(seq 10 169); do printf '%s ' "$OUT/data/real$k"; done)
# Both standardize each image with its session's statistics and train through white noise on the
# standardized inputs (models/README.md, session 11), the eye cameras centred on the session's neutral hold
# instead of its mean (every recording opens with one second of the face at rest, `--neutral-hold 1`):
# the eyes' rest — gaze, vergence, lids — is then known, not guessed (models/README.md, session 22).
SESSION="--session-normalization --session-reference eye_left eye_right --augment-input-noise 1 --lr-schedule cosine"
# Narrow geometric augmentation (shift 2 % of the side, scale 3 %, 2°; it was 5 %, 10 % and 10°): on real frames
# of unseen people it gains the tracking VAE 0.020 over four seeds, the baseline 0.001 (models/README.md,
# session 18).
GEOMETRY="--augment-shift 0.02 --augment-scale 0.03 --augment-rotation 2"
# The two side by side, one thread each (`--threads 1`: torch's and its BLAS library's): this network's small
# convolutions run slower on two threads than on one (the VAE's step: 0.38 s on two, 0.14 on one;
# docs/performance.md, session 11), and OpenBLAS's pool left at two threads spun while the other trained
# (the VAE's step beside the baseline 1.66 s instead of 0.17: session 20).
# The VAE's batch: 32 synthetic frames, as many as the baseline's, and 16 real ones (models/README.md, session 13).
# shellcheck disable=SC2086
$HM train --real $REAL --synthetic $SYN --out "$OUT/vae" --steps "$STEPS" --batch 48 --real-batch 16 --lr 1e-3 \
  --seed 0 --base-width "$WIDTH" --decoder-width 64 --lambda-a 20 --highpass-sigma 4 $SESSION $GEOMETRY \
  --checkpoint-every 500 --resume --threads 1 --quiet &
vae=$!
trap 'kill "$vae" 2>/dev/null' EXIT  # the VAE's training does not outlive a failed baseline
# shellcheck disable=SC2086
$HM train --baseline --synthetic $SYN --out "$OUT/baseline" --steps "$BASELINE_STEPS" --batch 32 --lr 1e-3 \
  --seed 0 --base-width "$WIDTH" --highpass-sigma 4 $SESSION $GEOMETRY --checkpoint-every 500 --resume --threads 1 \
  --quiet
wait "$vae"
trap - EXIT
echo "training: $(( $(date +%s) - start )) s" >&2
rm -rf "$OUT/default" "$OUT/baseline-synthetic-only"
$HM export "$OUT/vae/checkpoint.pt" --out "$OUT/default" --name default --int8 \
  --calibration-recording "$OUT/data/real10"
$HM export "$OUT/baseline/checkpoint.pt" --out "$OUT/baseline-synthetic-only" --name baseline-synthetic-only
# One JSON object: each evaluation recording's report and each model's scores averaged over the five.
# shellcheck disable=SC2046
$HM eval --model "$OUT/default" --model "$OUT/baseline-synthetic-only" --int8 --json \
  --recording $(for k in "" $MORE_EVAL; do printf '%s ' "$OUT/data/eval-real$k"; done)
echo "total: $(( $(date +%s) - start )) s" >&2
