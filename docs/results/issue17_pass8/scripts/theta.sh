#!/usr/bin/env bash
# issue 17 pass 8: the recovery classifier retrained with weighted failure rows, its threshold
# chosen on the validation failure windows; every other network the committed run's. Resumable.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
W=${1:-10}
R=work/runs/t8_theta_w$W
if [ ! -f $R/config.json ]; then
  mkdir -p $R.tmp && cp -r models/proposed/checkpoints models/proposed/config.json models/proposed/metrics.json $R.tmp/
  rm $R.tmp/checkpoints/recovery_classifier.pt && mv $R.tmp $R
fi
RECIPE=(--profile sim --threads 1
  --set proprio_networks=slow,gripper --set gripper_labels=grasp_window
  --set gripper_threshold=none --set exclude_missed_attempts=true
  --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3
  --set gaze_refinement_steps=2 --set proprio_normalisation=true
  --set proprio_fourier_octaves=6)
SHORT=(--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2)
dualres-train work/shards_d480 -o $R --resume --networks recovery_classifier "${RECIPE[@]}" "${SHORT[@]}" \
  --set recovery_positive_weight=$W --set recovery_threshold=none
date; echo trained
