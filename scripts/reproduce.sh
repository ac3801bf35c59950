#!/usr/bin/env bash
# Regenerate the committed converged run (models/proposed/) from nothing, into its own folder:
# record 240 scripted demonstrations, annotate, export with a 48 px fovea margin, train the eight
# networks with the committed run's recipe, evaluate 20 held-out trials, and print the result
# beside the committed one. Nothing under models/ is written. Every stage is resumable: rerun after an interruption and finished stages
# are skipped (a network interrupted mid-training continues from its last finished epoch).
# WORK=DIR puts everything elsewhere (default reproduce_out/, which .gitignore covers).
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
WORK=${WORK:-reproduce_out}
EPISODES=${EPISODES:-240}
COMMITTED=models/proposed
RUN="$WORK/run"
mkdir -p "$WORK"

[ -f "$WORK/logs/.done" ] || {
  dualres-sim record -o "$WORK/logs" --episodes "$EPISODES" --seed 0 --jobs 2 --force
  touch "$WORK/logs/.done"
}
dualres-annotate "$WORK"/logs/*.mcap -o "$WORK/annotations"
dualres-export "$WORK"/logs/*.mcap --annotations "$WORK/annotations" -o "$WORK/shards" \
  --variant dual --fovea-margin 48 --val-fraction 0.1 --seed 0 -j 2

# the committed run's recipe (docs/results.md): the sim profile with the grasp-window gripper,
# the end-effector pose in the slow and gripper heads, and the gripper threshold chosen on the
# validation close onsets
if [ -f "$RUN/config.json" ]; then mode=--resume; else mode=--force; fi
dualres-train "$WORK/shards" -o "$RUN" --profile sim --threads 1 $mode \
  --set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none
[ -f "$RUN/eval/report.json" ] ||
  dualres-eval "$RUN" --trials 20 --max-steps 300 -o "$RUN/eval" --force
python scripts/compare_reports.py "$COMMITTED/eval/report.json" "$RUN/eval/report.json"
