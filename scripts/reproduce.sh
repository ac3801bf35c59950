#!/usr/bin/env bash
# Regenerate the committed converged run (models/proposed/) from nothing, on this machine:
# record 240 scripted demonstrations, annotate, export with a 48 px fovea margin, train the
# eight networks with the sim profile, evaluate 20 held-out trials. Every stage is resumable:
# rerun the script after an interruption and finished stages are skipped.
# About 90 min on a 2-core CPU (docs/results.md). WORK=DIR keeps the intermediate data elsewhere.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
WORK=${WORK:-reproduce_out}
EPISODES=${EPISODES:-240}
RUN=${RUN:-models/proposed}
mkdir -p "$WORK"

[ -f "$WORK/logs/.done" ] || {
  dualres-sim record -o "$WORK/logs" --episodes "$EPISODES" --seed 0 --jobs 2 --overwrite
  touch "$WORK/logs/.done"
}
dualres-annotate "$WORK"/logs/*.mcap -o "$WORK/annotations"
dualres-export "$WORK"/logs/*.mcap --annotations "$WORK/annotations" -o "$WORK/shards" \
  --variant dual --fovea-margin 48 --val-fraction 0.1 --seed 0 -j 2
if [ -f "$RUN/metrics.json" ]; then resume=--resume; else resume=--force; fi
dualres-train "$WORK/shards" -o "$RUN" --profile sim --threads 1 $resume
dualres-eval "$RUN" --trials 20 --max-steps 300 -o "$RUN/eval" --force
