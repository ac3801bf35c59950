#!/usr/bin/env bash
# Regenerate the committed converged run (models/proposed/) from nothing, into its own folder:
# record 480 scripted demonstrations with DART-style noise, annotate, export with a 48 px fovea
# margin, train the nine networks with the committed run's recipe (three dualres-train calls: the
# gaze network first, whose errors set the other fovea networks' crop jitter), evaluate 20
# held-out trials, and print the result beside the committed one. Nothing under models/ is
# written. About 3 h on a 2-core CPU (measured: recording 35 min, export 4 min, training 2 h 10 min,
# evaluation 7 min), and on that machine the nine networks equal the committed ones. Every
# stage is resumable: rerun after an interruption and finished stages are skipped (a network
# interrupted mid-training continues from its last finished epoch).
# WORK=DIR puts everything elsewhere (default reproduce_out/, which .gitignore covers).
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
WORK=${WORK:-reproduce_out}
EPISODES=${EPISODES:-480}
COMMITTED=models/proposed
RUN="$WORK/run"
mkdir -p "$WORK"

[ -f "$WORK/logs/.done" ] || {
  dualres-sim record -o "$WORK/logs" --episodes "$EPISODES" --seed 0 --dart 0.5 --jobs 2 --resume
  touch "$WORK/logs/.done"
}
dualres-annotate "$WORK"/logs/*.mcap -o "$WORK/annotations"
dualres-export "$WORK"/logs/*.mcap --annotations "$WORK/annotations" -o "$WORK/shards" \
  --variant dual --fovea-margin 48 --val-fraction 0.1 --seed 0 -j 2

source scripts/recipe.sh  # RECIPE, LONG, SHORT: the committed run's recipe
train() {  # the networks $1, then the epoch options
  local nets=$1
  shift
  local mode=--resume
  [ -f "$RUN/config.json" ] || mode=--force
  dualres-train "$WORK/shards" -o "$RUN" "$mode" --networks "$nets" "${RECIPE[@]}" "$@"
}
train gaze "${LONG[@]}"
train fast,recovery,recovery_steps,gripper,recovery_classifier,speed_classifier "${SHORT[@]}"
train slow,gaze_refine "${LONG[@]}"
[ -f "$RUN/eval/report.json" ] ||
  dualres-eval "$RUN" --trials 20 --max-steps 300 -o "$RUN/eval" --force
python scripts/compare_reports.py "$COMMITTED/eval/report.json" "$RUN/eval/report.json"
echo "reproduce: the committed run's networks and this reproduction's:"
python scripts/compare_checkpoints.py "$COMMITTED" "$RUN" ||
  echo "reproduce: some networks differ from the committed run's (another CPU or library build" \
    "can change the floating-point results; the success rates above are what to compare)"
