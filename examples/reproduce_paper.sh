#!/usr/bin/env bash
# From nothing to the paper's Table I and Table II on our simulated hospital, on this CPU:
#   simulate (JuPedSim crowds, robot clips, future-MoD targets) -> encode (frozen flowstats
#   encoder, cached) -> train EgoMoD (cpu preset) for the 10 s and the 20 s horizon ->
#   evaluate on the held-out scene -> tables in benchmarks/results/hospital/.
# Usage: bash examples/reproduce_paper.sh [WORK_DIR]   (default: runs/reproduce)
# Every step's wall time is printed and written to WORK_DIR/timings.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
work="${1:-runs/reproduce}"
epochs="${EPOCHS:-40}"
lr="${LR:-1e-3}"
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
step simulate egomod simulate --site hospital --out "$work/data" --workers 2 --seed 0
for h in 10 20; do
  step "train_${h}s" egomod train --data "$work/data" --out "$work/train_${h}s" --horizon "$h" \
    --epochs "$epochs" --lr "$lr" --seed 0
done
step evaluate egomod evaluate --data "$work/data" \
  --checkpoint "10=$work/train_10s/best.pt" --checkpoint "20=$work/train_20s/best.pt" \
  --out benchmarks/results/hospital
echo "total $(( $(date +%s) - t_all )) s" | tee -a "$timings"
cp "$timings" benchmarks/results/hospital/timings.txt
