#!/usr/bin/env bash
# issue 17 pass 6: R4 of d480r (--frames jpeg) with 2 and 1 refinements, 20 trials each, in parallel
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
R=work/runs/d480r
( [ -f $R/eval_jpeg_r2/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --frames jpeg --gaze-refinement 2 -o $R/eval_jpeg_r2 -q > $R.r4r2.log 2>&1 ) &
( [ -f $R/eval_jpeg_r1/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --frames jpeg --gaze-refinement 1 -o $R/eval_jpeg_r1 -q > $R.r4r1.log 2>&1 ) &
wait
for e in r2 r1; do python scripts/probe_gaze.py $R/eval_jpeg_$e/rollouts > $R.probe_$e.txt 2>&1 || true; done
date; echo evaluated
