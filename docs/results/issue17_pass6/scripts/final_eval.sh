#!/usr/bin/env bash
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
dualres-eval models/proposed --trials 20 --max-steps 300 -o models/proposed/eval --force -q > work/exp6/final_r4.log 2>&1 &
dualres-eval models/proposed --trials 20 --max-steps 300 --gaze oracle -o models/proposed/eval_oracle --force -q > work/exp6/final_r3.log 2>&1 &
wait; date; echo evaluated
