#!/usr/bin/env bash
# issue 17 pass 8: Table I, an alternative threshold (mu1+sigma1, the paper's best alternative) on
# the committed run: its own annotation and export of the same 480 logs, then the four networks
# the fast/slow labels change (fast, slow, the speed classifier, and pi_rec on the slow recovery
# steps) trained again with the committed
# recipe; the other five are the committed run's. Resumable: rerun to continue.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
LOGS=${LOGS:-reproduce_out/logs}
A=work/annotations_mu1s1 SH=work/shards_mu1s1 R=work/runs/t8_mu1s1
dualres-annotate $LOGS/*.mcap --threshold mu1+sigma1 -o $A
dualres-export $LOGS/*.mcap --annotations $A -o $SH --variant dual --fovea-margin 48 \
  --val-fraction 0.1 --seed 0 -j ${JOBS:-1}
if [ ! -f $R/config.json ]; then
  mkdir -p $R.tmp && cp -r models/proposed/checkpoints models/proposed/config.json $R.tmp/
  rm $R.tmp/checkpoints/{fast,slow,recovery,speed_classifier}.pt && mv $R.tmp $R
fi
source scripts/recipe.sh  # RECIPE, LONG, SHORT: the committed run's recipe
dualres-train $SH -o $R --resume --networks fast,recovery,speed_classifier "${RECIPE[@]}" \
  "${SHORT[@]}"
dualres-train $SH -o $R --resume --networks slow "${RECIPE[@]}" \
  "${LONG[@]}"
[ -f $R/eval/report.json ] || dualres-eval $R --trials 20 --max-steps 300 -o $R/eval --force -q
date; echo done
