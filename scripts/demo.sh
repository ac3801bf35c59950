#!/usr/bin/env bash
# The whole dualres pipeline on the bundled sample_logs/: record -> validate -> annotate ->
# export -> train (quick preset) -> eval (Algorithm 1 in MuJoCo) -> viz. Idempotent: reruns
# start the outputs over in demo_out/.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
OUT=${DEMO_OUT:-demo_out}
TRIALS=${DEMO_TRIALS:-2}
MAX_STEPS=${DEMO_MAX_STEPS:-200}
mkdir -p "$OUT"
start=$(date +%s)
stage() { echo; echo "== [$(( $(date +%s) - start ))s] $*"; }

stage "1/8 record one more episode with the scripted teleoperator (dualres-sim record)"
dualres-sim record -o "$OUT/recorded" --episodes 1 --seed 100 --force

stage "2/8 check the logs against the contract (dualres-validate; one line per log that passes)"
dualres-validate sample_logs "$OUT/recorded"

stage "3/8 fast/slow by the GMM threshold + failure/recovery windows (dualres-annotate)"
dualres-annotate sample_logs "$OUT/recorded" -o "$OUT/annotations" --compare-thresholds --force

stage "4/8 training shards: 142x120 stereo fovea (+48 px context) + 128x72 stereo periphery (dualres-export)"
dualres-export sample_logs "$OUT/recorded" --annotations "$OUT/annotations" -o "$OUT/shards" --val-fraction 0.2 --force

stage "5/8 train the nine networks, the proposed recipe at the quick preset's budget (dualres-train)"
dualres-train "$OUT/shards" -o "$OUT/run" --preset quick --force

stage "6/8 Algorithm 1 in the simulator on held-out seeds, the quick run (dualres-eval)"
dualres-eval "$OUT/run" --trials "$TRIALS" --max-steps "$MAX_STEPS" -o "$OUT/eval" --force

REPORT=models/proposed_dagger_gaze_refine/eval/report.json  # the best committed run (models/README.md)
COMMITTED=$(dirname "$(dirname "$REPORT")")
if [ -f "$COMMITTED/config.json" ] && [ -f "$REPORT" ]; then
  seeds=$(python scripts/demo_result.py seeds "$REPORT")
  max_steps=$(python -c "import json; print(json.load(open('$REPORT'))['max_steps'])")
  frames=$(python -c "import json; print(json.load(open('$REPORT')).get('frames', 'raw'))")
  stage "7/8 the committed run $COMMITTED/: two of its report's trials again (dualres-eval --seeds $seeds)"
  dualres-eval "$COMMITTED" --seeds "$seeds" --max-steps "$max_steps" --frames "$frames" \
    -o "$OUT/eval_committed" --force
fi

stage "8/8 Rerun recordings (dualres-viz --save)"
first=$(ls sample_logs/*.mcap | head -n 1)
dualres-viz "$first" --annotations "$OUT/annotations" --save "$OUT/episode.rrd"
dualres-viz --summary "$OUT/annotations" --save "$OUT/summary.rrd"
# the committed run's rollout (its first replayed trial: a pick when the report has one)
rollout=$(ls "$OUT"/eval_committed/rollouts/*.mcap 2>/dev/null | head -n 1 || true)
[ -n "$rollout" ] || rollout=$(ls "$OUT"/eval/rollouts/*.mcap 2>/dev/null | head -n 1 || true)
if [ -n "$rollout" ]; then dualres-viz "$rollout" --save "$OUT/rollout.rrd"; fi

stage "done in $(( $(date +%s) - start ))s; wrote:"
cat <<TXT
  $OUT/recorded/        a freshly recorded episode (contract MCAP)
  $OUT/annotations/     <log>.annot.mcap sidecars, summary.json, speed histogram PNG
  $OUT/shards/          Arrow training shards + manifest.json
  $OUT/run/             checkpoints, metrics.json, config.json, training_curves.png
  $OUT/eval/            report.json, success.png, rollouts/*.mcap (the quick run)
  $OUT/eval_committed/  the same for the committed run $COMMITTED/
  $OUT/episode.rrd, summary.rrd, rollout.rrd (${rollout:-no rollout})
TXT
echo
python scripts/demo_result.py block "$OUT" "$REPORT"
