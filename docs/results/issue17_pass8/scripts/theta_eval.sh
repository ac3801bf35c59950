#!/usr/bin/env bash
# issue 17 pass 8: closed loop with the retrained recovery classifier: tuning seeds, then held-out
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
R=work/runs/t8_theta_w${1:-10}
[ -f $R/eval_tune/report.json ] || dualres-eval $R --trials 20 --seed-offset 200000 --max-steps 300 -o $R/eval_tune --force -q
date; echo tuned
