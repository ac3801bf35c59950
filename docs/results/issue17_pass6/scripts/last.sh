#!/usr/bin/env bash
# issue 17 pass 6: two cheap levers on the committed run: 3 refinements; the gripper's threshold at
# 0.9 (a copy whose gripper checkpoint's decision_threshold is 0.9, what gripper_threshold=0.9 saves)
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
R=work/runs/t09
if [ ! -d $R ]; then mkdir -p $R; cp -r models/proposed/checkpoints models/proposed/config.json models/proposed/metrics.json $R/
python - <<'PY'
from pathlib import Path
from dualres.train.checkpoint import load_checkpoint, save_checkpoint
p = Path("work/runs/t09/checkpoints/gripper.pt"); c = load_checkpoint(p); c["decision_threshold"] = 0.9; save_checkpoint(p, c)
PY
fi
( [ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -o $R/eval -q > $R.r4.log 2>&1 ) &
( [ -f work/runs/refine3/eval/report.json ] || dualres-eval models/proposed --trials 20 --max-steps 300 --gaze-refinement 3 -o work/runs/refine3/eval -q > work/runs/refine3.r4.log 2>&1 ) &
wait; date; echo done
