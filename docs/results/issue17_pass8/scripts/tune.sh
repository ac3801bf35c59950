#!/usr/bin/env bash
# issue 17 pass 8: the recovery threshold, chosen on tuning seeds 200000-200019 (no training
# episode, not the reported held-out seeds). Resumable.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
for th in "$@"; do
  o=work/exp8/tune_$th
  [ -f $o/report.json ] || dualres-eval models/proposed --trials 20 --seed-offset 200000 --max-steps 300 --recovery-threshold $th -o $o --force -q
done
date; echo done
