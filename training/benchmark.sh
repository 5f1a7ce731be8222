#!/usr/bin/env bash
# PPO over training seeds and scenes (CleanRL-style), one run at a time:
#   bash training/benchmark.sh [runs/bench]
#   SCENES=default DEFAULT_STEPS=1e7 bash training/benchmark.sh runs/bench10m
# Each run writes <out>/ppo-<scene>-<seed>/summary.json; a killed benchmark
# re-run with the same arguments resumes its unfinished run. Aggregate with
#   python -m eelenv.training.summarize <out>
set -euo pipefail
OUT=${1:-runs/bench}
PY=${PYTHON:-python}
SCENES=${SCENES:-default forward}
SEEDS=${SEEDS:-0 1 2}
for scene in $SCENES; do
  if [ "$scene" = forward ]; then steps=${FORWARD_STEPS:-1e6}; else steps=${DEFAULT_STEPS:-1e7}; fi
  for seed in $SEEDS; do
    run="$OUT/ppo-$scene-$seed"
    if [ -f "$run/summary.json" ]; then continue; fi
    if [ -f "$run/checkpoint.pkl" ]; then resume=--resume; else resume=; fi
    $PY -m eelenv.training.train --algo ppo --scene "$scene" --seed "$seed" --timesteps "$steps" \
      --eval-freq 2e5 --out "$run" --no-progress $resume
  done
done
