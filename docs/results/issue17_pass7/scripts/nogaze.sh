#!/usr/bin/env bash
# issue 17 pass 7: Table I (b) no_gaze_128x72 on the committed run's data and recipe (every
# network on the 128x72 periphery; no gaze network, no refinement). Resumable: rerun to continue.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
R=work/runs/t7_ng
RECIPE="--ablation no_gaze_128x72 --profile sim --threads 1 --set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gripper --set gripper_offtarget_fraction=0.3 --set proprio_normalisation=true --set proprio_fourier_octaves=6"
SHORT="--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2"
LONG="--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0"
mode() { [ -f $R/config.json ] && echo --resume || echo --force; }
dualres-train work/shards_d480 -o $R $(mode) --networks fast,recovery,recovery_steps,gripper,recovery_classifier,speed_classifier $RECIPE $SHORT
dualres-train work/shards_d480 -o $R --resume --networks slow $RECIPE $LONG
[ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -o $R/eval --force -q  # an evaluation cut off starts again
date; echo done
