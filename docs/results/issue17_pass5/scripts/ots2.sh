#!/usr/bin/env bash
# issue 17 pass 5: gripper with the gripper state (gripper_state_networks=gaze,gripper) and off-target crops
# (ot30s and ot0s ran an earlier copy without the EXTRA hook: the same command with EXTRA unset)
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
export PATH=.venv/bin:$PATH MUJOCO_GL=egl
RECIPE="--set proprio_networks=slow,gripper --set gripper_labels=grasp_window --set gripper_threshold=none --set gripper_state_networks=gaze,gripper"
one() {  # $1 name, $2 fraction, $3 eval (1/0)
  local R=work/runs/$1
  if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/prop_cg/config.json work/runs/prop_cg/metrics.json $R/; cp work/runs/prop_cg/checkpoints/*.pt $R/checkpoints/; rm $R/checkpoints/gripper.pt; fi
  [ -f $R/.done ] || { dualres-train work/shards -o $R --profile sim --threads 1 --resume --networks gripper $RECIPE --set gripper_offtarget_fraction=$2 ${EXTRA:-} > $R.log 2>&1 && touch $R/.done; }
  python scripts/probe_offtarget.py work/shards $R > $R.offtarget.txt
  [ "$3" = 1 ] || return 0
  [ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -q > $R.r4.log 2>&1
  python scripts/probe_rollout.py $R/eval/rollouts/*.mcap > $R.probe.txt 2>&1 || true
}
one ${1:-ot30s} ${2:-0.3} ${3:-1}
date; echo done
