#!/usr/bin/env bash
# PPO over training seeds and scenes (CleanRL-style), one run at a time:
#   bash training/benchmark.sh [runs/bench]
# Each run writes runs/bench/ppo-<scene>-<seed>/summary.json; aggregate with
#   python -m training.summarize runs/bench
set -euo pipefail
OUT=${1:-runs/bench}
PY=${PYTHON:-python}
for scene in default forward; do
  steps=4e6; [ "$scene" = forward ] && steps=1e6
  for seed in 0 1 2; do
    run="$OUT/ppo-$scene-$seed"
    if [ -f "$run/summary.json" ]; then continue; fi
    if [ -f "$run/checkpoint.pkl" ]; then resume=--resume; else resume=; fi
    $PY -m training.train --algo ppo --scene "$scene" --seed "$seed" --timesteps "$steps" \
      --eval-freq 2e5 --out "$run" --no-progress $resume
  done
done
