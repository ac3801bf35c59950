#!/usr/bin/env bash
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
R=work/runs/d480rp
[ -f $R/eval_jpeg/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --frames jpeg -o $R/eval_jpeg -q > $R.r4.log 2>&1 &
until [ -f work/runs/d480rs/.done ]; do sleep 20; done
R=work/runs/d480rps
if [ ! -d $R ]; then mkdir -p $R/checkpoints; cp work/runs/d480rp/config.json work/runs/d480rp/metrics.json $R/; cp work/runs/d480rp/checkpoints/*.pt $R/checkpoints/; cp work/runs/d480rs/checkpoints/slow.pt $R/checkpoints/; fi
[ -f $R/eval_jpeg/report.json ] || dualres-eval $R --trials 20 --max-steps 300 --frames jpeg -o $R/eval_jpeg -q > $R.r4.log 2>&1 &
wait
date; echo evaluated
