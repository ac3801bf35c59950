#!/usr/bin/env bash
# issue 17 pass 5: d480 with the gripper of the fourth pass's recipe (no gripper state, no off-target crops); R3 then R4
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
export PATH=.venv/bin:$PATH MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set exclude_missed_attempts=true --set gripper_state_networks=gaze"
R=work/runs/d480g
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/d480/config.json work/runs/d480/metrics.json $R/; cp work/runs/d480/checkpoints/*.pt $R/checkpoints/; rm $R/checkpoints/gripper.pt; fi
[ -f $R/.done ] || { dualres-train work/shards_d480 -o $R --profile sim --threads 1 --resume --networks gripper $RECIPE > $R.log 2>&1 && touch $R/.done; }
[ -f $R/eval_oracle/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --gaze oracle -o $R/eval_oracle -q > $R.r3.log 2>&1
[ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -q > $R.r4.log 2>&1
date; echo done
