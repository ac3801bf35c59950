# shellcheck shell=bash
# The committed run's training recipe (docs/results.md, sixth and seventh passes), sourced by
# scripts/reproduce.sh and by the experiment scripts that retrain parts of the committed run
# (docs/results/issue17_pass8/scripts/): the sim profile with the grasp-window gripper that also
# sees the gripper state and trains on off-target crops, the end-effector pose (standardised, and
# its Fourier features) in the slow and gripper heads, the missed attempts out of the slow
# policy's rows, the gaze refinement; the gaze network, the slow policy and the refinement trained
# 20 capped epochs with a cosine schedule (LONG), the other networks 8 with early stopping (SHORT)
RECIPE=(--profile sim --threads 1
  --set proprio_networks=slow,gripper --set gripper_labels=grasp_window
  --set gripper_threshold=none --set exclude_missed_attempts=true
  --set gripper_state_networks=gaze,gripper --set gripper_offtarget_fraction=0.3
  --set gaze_refinement_steps=2 --set proprio_normalisation=true
  --set proprio_fourier_octaves=6)
LONG=(--epochs 20 --set lr_schedule=cosine --set early_stopping_patience=0)
SHORT=(--epochs 8 --set lr_schedule=constant --set early_stopping_patience=2)
