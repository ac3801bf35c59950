#!/usr/bin/env bash
# issue 17 pass 8: the recovery classifier retrained with weighted failure rows, its threshold
# chosen on the validation failure windows; every other network the committed run's. Resumable.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
W=${1:-10}
R=work/runs/t8_theta_w$W
if [ ! -f $R/config.json ]; then
  mkdir -p $R.tmp && cp -r models/proposed/checkpoints models/proposed/config.json models/proposed/metrics.json $R.tmp/
  rm $R.tmp/checkpoints/recovery_classifier.pt && mv $R.tmp $R
fi
source scripts/recipe.sh  # RECIPE, LONG, SHORT: the committed run's recipe
dualres-train work/shards_d480 -o $R --resume --networks recovery_classifier "${RECIPE[@]}" "${SHORT[@]}" \
  --set recovery_positive_weight=$W --set recovery_threshold=none
date; echo trained
