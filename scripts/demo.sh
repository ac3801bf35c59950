#!/usr/bin/env bash
# The whole dualres pipeline on the bundled sample_logs/: record -> validate -> annotate ->
# export -> train (quick profile) -> eval (Algorithm 1 in MuJoCo) -> viz. Idempotent: reruns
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

stage "1/7 record one more episode with the scripted teleoperator (dualres-sim record)"
dualres-sim record -o "$OUT/recorded" --episodes 1 --seed 100 --force

stage "2/7 check the logs against the contract (dualres-validate)"
dualres-validate sample_logs/*.mcap "$OUT"/recorded/*.mcap

LOGS=(sample_logs/*.mcap "$OUT"/recorded/*.mcap)
stage "3/7 fast/slow by the GMM threshold + failure/recovery windows (dualres-annotate)"
dualres-annotate "${LOGS[@]}" -o "$OUT/annotations" --compare-thresholds --force

stage "4/7 training shards: 142x120 stereo fovea (+48 px context) + 128x72 stereo periphery (dualres-export)"
dualres-export "${LOGS[@]}" --annotations "$OUT/annotations" -o "$OUT/shards" --val-fraction 0.2 --fovea-margin 48 --force

stage "5/7 train the eight networks, quick profile (dualres-train)"
dualres-train "$OUT/shards" -o "$OUT/run" --profile quick --force

stage "6/7 Algorithm 1 in the simulator on held-out seeds (dualres-eval)"
dualres-eval "$OUT/run" --trials "$TRIALS" --max-steps "$MAX_STEPS" -o "$OUT/eval" --force

if [ -f models/proposed/config.json ]; then
  stage "6b/7 the converged run committed in models/proposed/ (dualres-eval)"
  cat <<'TXT'
The quick run above trains each network for a few dozen batches on 6 episodes: it shows the
training and evaluation steps, not a policy (expect pick and thread 0/2). models/proposed/ is the
sim-profile run on 240 recorded demonstrations (make reproduce regenerates it, ~90 min on 2
cores). On 20 held-out seeds it picks 1/20 and threads 0/20: the method is not yet shown to work
at this scale; docs/results.md has the ladder that says where it breaks. Evaluating it here:
TXT
  dualres-eval models/proposed --trials "$TRIALS" --max-steps "$MAX_STEPS" -o "$OUT/eval_proposed" --force
fi

stage "7/7 Rerun recordings (dualres-viz --save)"
first=$(ls sample_logs/*.mcap | head -n 1)
dualres-viz "$first" --annotations "$OUT/annotations" --save "$OUT/episode.rrd"
dualres-viz --summary "$OUT/annotations" --save "$OUT/summary.rrd"
rollout=$(ls "$OUT"/eval_proposed/rollouts/*.mcap "$OUT"/eval/rollouts/*.mcap 2>/dev/null | head -n 1 || true)
if [ -n "$rollout" ]; then dualres-viz "$rollout" --save "$OUT/rollout.rrd"; fi

stage "done in $(( $(date +%s) - start ))s; wrote:"
cat <<TXT
  $OUT/recorded/                 a freshly recorded episode (contract MCAP)
  $OUT/annotations/              <log>.annot.mcap sidecars, summary.json, speed histogram PNG
  $OUT/shards/                   Arrow training shards + manifest.json
  $OUT/run/                      checkpoints, metrics.json, config.json
  $OUT/eval/                     report.json + rollouts/*.mcap (contract logs + predicted gaze, branch)
  $OUT/eval_proposed/            the same for the committed converged run models/proposed/
  $OUT/episode.rrd, summary.rrd, rollout.rrd   open with: .venv/bin/rerun $OUT/episode.rrd
TXT
