#!/usr/bin/env bash
# PPO over training seeds and scenes (CleanRL-style), one run at a time:
#   bash training/benchmark.sh [runs/bench]
#   SCENES=default DEFAULT_STEPS=1e7 bash training/benchmark.sh runs/bench10m
# Runs in the repository's .venv (made by ./eel on first use; PYTHON=... overrides).
# Each run writes <out>/ppo-<scene>-<seed>/summary.json; a killed benchmark
# re-run with the same arguments resumes its unfinished run. Aggregate with
#   .venv/bin/python -m eelenv.training.summarize <out>
# Other knobs: SEEDS ("0 1 2"), FORWARD_STEPS (1e6), EVAL_FREQ (2e5), EXTRA_ARGS
# (passed to every run, e.g. "--hyperparams my.yml").
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=${1:-runs/bench}
if [ -z "${PYTHON:-}" ]; then
  "$ROOT/eel" --help >/dev/null  # sets up .venv on first use, then a no-op
  PYTHON="$ROOT/.venv/bin/python"
fi
SCENES=${SCENES:-default forward}
SEEDS=${SEEDS:-0 1 2}
EVAL_FREQ=${EVAL_FREQ:-2e5}
read -r -a extra <<< "${EXTRA_ARGS:-}"
for scene in $SCENES; do
  if [ "$scene" = forward ]; then steps=${FORWARD_STEPS:-1e6}; else steps=${DEFAULT_STEPS:-1e7}; fi
  for seed in $SEEDS; do
    run="$OUT/ppo-$scene-$seed"
    if [ -f "$run/summary.json" ]; then continue; fi
    resume=()
    if [ -f "$run/checkpoint.npz" ] || [ -f "$run/checkpoint.prev.npz" ]; then resume=(--resume); fi
    "$PYTHON" -m eelenv.training.train --algo ppo --scene "$scene" --seed "$seed" \
      --timesteps "$steps" --eval-freq "$EVAL_FREQ" --out "$run" --no-progress \
      "${resume[@]}" "${extra[@]}"
  done
done
