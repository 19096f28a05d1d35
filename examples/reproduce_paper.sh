#!/usr/bin/env bash
# From nothing to the paper's Table I and Table II on our simulated hospital, on this CPU:
#   scene family (200 scenes drawn from maps/hospital/flows.yaml, split by whole scene
#   160 / 20 / 20) -> simulate (JuPedSim crowds, robot clips, future-MoD targets) -> encode
#   (the robot's person detections on the world token grid, cached) -> train EgoMoD (world
#   preset) for the 10 s and the 20 s horizon -> evaluate on the 20 held-out test scenes ->
#   tables in benchmarks/results/hospital/.
# Usage: bash examples/reproduce_paper.sh [WORK_DIR]   (default: runs/reproduce)
#   RESULTS=DIR writes the tables there instead of benchmarks/results/hospital.
# Coarser than the paper, to fit ~60 min on 2 cores: 60 clips per scene every 3 s, EPOCHS=2
# epochs per horizon (the paper: 50); EPOCHS, LR, SCENES override. Run end to end on
# 2026-12-16 (benchmarks/results/hospital/README.md, "Reproduction"): 52 min on this 2-core
# CPU (simulate 528 s, train 1,436 s and 767 s, evaluate 402 s; ~41 min without a stray job
# that shared the first training).
# Every step's wall time is printed and written to WORK_DIR/timings.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-runs/reproduce}"
epochs="${EPOCHS:-2}"
lr="${LR:-2e-3}"
scenes="${SCENES:-200}"
results="${RESULTS:-benchmarks/results/hospital}"
mkdir -p "$work"
timings="$work/timings.txt"
: > "$timings"
t_all=$(date +%s)
step() {  # step NAME COMMAND...
  local name="$1"; shift
  local t0; t0=$(date +%s)
  echo "== $name: $*"
  "$@"
  echo "$name $(( $(date +%s) - t0 )) s" | tee -a "$timings"
}
step simulate egomod simulate --site hospital --family "$scenes" --out "$work/data" \
  --workers 2 --seed 0
for h in 10 20; do
  step "train_${h}s" egomod train --data "$work/data" --out "$work/train_${h}s" --horizon "$h" \
    --preset world --epochs "$epochs" --batch-size 16 --lr "$lr" --seed 0 --threads 2
done
step evaluate egomod evaluate --data "$work/data" \
  --checkpoint "10=$work/train_10s/best.pt" --checkpoint "20=$work/train_20s/best.pt" \
  --out "$results"
echo "total $(( $(date +%s) - t_all )) s" | tee -a "$timings"
cp "$timings" "$results/timings.txt"
