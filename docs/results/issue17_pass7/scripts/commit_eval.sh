#!/usr/bin/env bash
# issue 17 pass 7: the committed run's reports (the Done-when command, 500 steps) and the oracle rung
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
( dualres-eval models/proposed --trials 20 --force -q > work/exp7/committed_r4.log 2>&1 ) &
( dualres-eval models/proposed --trials 20 --gaze oracle -o models/proposed/eval_oracle --force -q > work/exp7/committed_r3.log 2>&1 ) &
wait; date; echo done
