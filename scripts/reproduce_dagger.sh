#!/usr/bin/env bash
# Rebuild the DAgger runs of models/ from their base run, by the recipe that made the committed
# ones (models/README.md, experiments/reports/dagger_approach/README.md), into $WORK/dagger/:
#   1 proposed_dagger             the recovery networks retrained on the base run's own misses
#   2 proposed_dagger_approach    the slow policy retrained on the operator's attempts from where
#                                 the policy's own aim brought the tip
#   3 proposed_dagger_second_round  both again on the second round's own states, the recovery
#                                 classifier trained 40 cosine epochs
#   4 proposed_dagger_gaze_refine the gaze refinement retrained on the round's logs
# then evaluates the last on the held-out seeds of its committed report and prints both. Nothing
# under models/ is written; every stage is resumable (rerun after an interruption). The base is
# BASE (default models/proposed; after `make reproduce`, BASE=reproduce_out/run rebuilds the
# chain from nothing). The takeovers ran in two processes of half the trials each, as here, which
# names their logs as the committed runs' shards name them.
#
# Where the committed runs' history differs (said in models/README.md): models/proposed_dagger was
# trained in two calls (the one call here gives the same recovery classifier, other floating-point
# values of the other two), and two approach takeovers the operator never took over (seeds 220045,
# 220087) were left out of the every-step exports by hand. So compare the success rates; the
# networks are not expected to be tensor-identical.
#
# SMOKE=1 runs every stage at a tiny budget (2 demonstrations, 2 takeovers of each kind, 60-step
# episodes, the quick preset): the plumbing in minutes, not a policy.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
WORK=${WORK:-reproduce_out}
BASE=${BASE:-models/proposed}
D="$WORK/dagger"
THRESHOLD=0.004496991802951682 # the committed run's speed threshold (m per step)
EXPORT=(--variant dual --fovea-margin 48 --val-fraction 0.1 --seed 0 -j 2)
# the takeovers' processes: trials in each (the first round's 105 after the base run's misses, the
# same 105 recorded again in one process for the second round, 160 of each other kind)
if [ "${SMOKE:-0}" = 1 ]; then
  DEMOS=2 SHORT=60 LONG=60 PRESET=quick EVAL_TRIALS=2 EXPORT[5]=0.5
  MISSES=(1 1) MISSES_AGAIN=(2) TAKEOVERS=(1 1)
else
  DEMOS=160 SHORT=250 LONG=400 PRESET=proposed EVAL_TRIALS=60
  MISSES=(60 45) MISSES_AGAIN=(105) TAKEOVERS=(80 80)
fi
TRAIN=(--preset "$PRESET" --set recovery_positive_weight=5)
if [ ! -f "$BASE/config.json" ]; then
  echo "reproduce_dagger: BASE=$BASE: not a run written by dualres-train (no config.json);" \
    "name one, e.g. BASE=models/proposed or, after make reproduce, BASE=$WORK/run" >&2
  exit 2
fi
mkdir -p "$D"

cat <<PLAN
reproduce_dagger: 4 runs from $BASE into $D/; each stage resumes where it stopped
  1 record $DEMOS demonstrations; takeovers after $BASE's misses; train 3 networks
  2 takeovers of run 1 in front of the eye; train the slow policy
  3 takeovers of run 2 in front of the eye; the slow policy, the recovery classifier; takeovers
    after that run's misses; the 3 recovery networks; the classifier 40 epochs
  4 the gaze refinement on the same logs; evaluate $EVAL_TRIALS held-out trials
PLAN

done_or() { [ -f "$1" ] || { "${@:2}" && touch "$1"; }; }

# dualres-eval --takeover WHEN by RUN from seed OFFSET, one process per count given (OUT_a, OUT_b,
# ...: the committed runs' shards name each log by its process's trial number and its seed)
takeover_part() {
  local run=$1 when=$2 dir=$3 n=$4 from=$5 steps=$6 again=--force
  [ -f "$dir/plan.json" ] && again=--resume
  [ -f "$dir/report.json" ] || dualres-eval "$run" --takeover "$when" --trials "$n" \
    --seed-offset "$from" --max-steps "$steps" --threads 1 -o "$dir" "$again"
}
takeover() {
  local out=$1 run=$2 when=$3 from=$4 steps=$5 suffix=(a b c d) i=0 pids=() n pid
  shift 5
  for n in "$@"; do
    takeover_part "$run" "$when" "${out}_${suffix[$i]}" "$n" "$from" "$steps" &
    pids+=($!)
    from=$((from + n)) i=$((i + 1))
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
}
logs() { for dir in "$@"; do ls "$dir"_?/rollouts/*.mcap; done; }

# dualres-train SHARDS -o RUN ... resumably
train() {
  local shards=$1 run=$2 mode=--force
  [ -f "$run/config.json" ] && mode=--resume
  done_or "$run/.trained" dualres-train "$shards" -o "$run" "${TRAIN[@]}" "${@:3}" --threads 2 "$mode"
}

echo "== 1 proposed_dagger: DAgger on the recovery branch"
done_or "$D/demos/.done" dualres-sim record -o "$D/demos" --episodes "$DEMOS" --seed 0 --dart 0.5 \
  --jobs 2 --resume
takeover "$D/round1_miss" "$BASE" miss 210000 "$SHORT" "${MISSES[@]}"
mapfile -t R1 < <(ls "$D"/demos/*.mcap; logs "$D/round1_miss")
done_or "$D/round1/.annotated" dualres-annotate "${R1[@]}" -o "$D/round1/annotations" -q --force
done_or "$D/round1/.exported" dualres-export "${R1[@]}" --annotations "$D/round1/annotations" \
  -o "$D/round1/shards" "${EXPORT[@]}" --force
train "$D/round1/shards" "$D/proposed_dagger" --base "$BASE" \
  --networks recovery,recovery_classifier,recovery_steps

echo "== 2 proposed_dagger_approach: DAgger on the approach"
takeover "$D/approach1" "$D/proposed_dagger" approach 220000 "$LONG" "${TAKEOVERS[@]}"
mapfile -t A1 < <(ls "$D"/demos/*.mcap; logs "$D/approach1")
done_or "$D/approach1/.annotated" dualres-annotate "${A1[@]}" --threshold "$THRESHOLD" \
  -o "$D/approach1/annotations" -q --force
done_or "$D/approach1/.exported" dualres-export "${A1[@]}" --annotations "$D/approach1/annotations" \
  --after-takeover -o "$D/approach1/shards" "${EXPORT[@]}" --force
train "$D/approach1/shards" "$D/proposed_dagger_approach" --base "$D/proposed_dagger" --networks slow

echo "== 3 proposed_dagger_second_round: a second round over the whole loop"
takeover "$D/approach2" "$D/proposed_dagger_approach" approach 230000 "$LONG" "${TAKEOVERS[@]}"
mapfile -t A2 < <(ls "$D"/demos/*.mcap; logs "$D/approach1" "$D/approach2")
R2=$D/round2
takeover "$R2/miss_again" "$BASE" miss 210000 "$SHORT" "${MISSES_AGAIN[@]}"
mapfile -t M1 < <(logs "$R2/miss_again")
done_or "$R2/.annotated" dualres-annotate "${A2[@]}" "${M1[@]}" --threshold "$THRESHOLD" \
  -o "$R2/annotations" -q --force
done_or "$R2/.exported_after" dualres-export "${A2[@]}" --annotations "$R2/annotations" \
  --after-takeover -o "$R2/shards_after" "${EXPORT[@]}" --force
train "$R2/shards_after" "$R2/slow" --base "$D/proposed_dagger_approach" --networks slow
done_or "$R2/.exported_every_step" dualres-export "${A2[@]}" "${M1[@]}" \
  --annotations "$R2/annotations" -o "$R2/shards_every_step" "${EXPORT[@]}" --force
train "$R2/shards_every_step" "$R2/classifier" --base "$R2/slow" --networks recovery_classifier
takeover "$R2/own_miss" "$R2/classifier" miss 260000 "$SHORT" "${TAKEOVERS[@]}"
mapfile -t M2 < <(logs "$R2/own_miss")
done_or "$R2/.annotated_own_miss" dualres-annotate "${M2[@]}" --threshold "$THRESHOLD" \
  -o "$R2/annotations_own_miss" -q --force
mkdir -p "$R2/annotations_all"
cp "$R2"/annotations/*.annot.mcap "$R2"/annotations_own_miss/*.annot.mcap "$R2/annotations_all/"
done_or "$R2/.exported_all" dualres-export "${A2[@]}" "${M1[@]}" "${M2[@]}" \
  --annotations "$R2/annotations_all" -o "$R2/shards_all" "${EXPORT[@]}" --force
train "$R2/shards_all" "$R2/recovery" --base "$R2/slow" \
  --networks recovery,recovery_classifier,recovery_steps
train "$R2/shards_all" "$D/proposed_dagger_second_round" --base "$R2/recovery" \
  --networks recovery_classifier --set recovery_classifier.epochs=40 \
  --set recovery_classifier.lr_schedule=cosine --set recovery_classifier.early_stopping_patience=0

echo "== 4 proposed_dagger_gaze_refine: the gaze refinement on the round's logs"
RUN=$D/proposed_dagger_gaze_refine
train "$R2/shards_all" "$RUN" --base "$D/proposed_dagger_second_round" --networks gaze_refine
COMMITTED=models/proposed_dagger_gaze_refine
offset=$(python -c "import json; print(json.load(open('$COMMITTED/eval/report.json'))['seeds'][0])")
again=--force
[ -f "$RUN/eval/plan.json" ] && again=--resume
[ -f "$RUN/eval/report.json" ] || dualres-eval "$RUN" --trials "$EVAL_TRIALS" --seed-offset "$offset" \
  --max-steps 400 -o "$RUN/eval" "$again"
python scripts/compare_reports.py "$COMMITTED/eval/report.json" "$RUN/eval/report.json"
echo "reproduce_dagger: the committed run's networks and this rebuild's:"
python scripts/compare_checkpoints.py "$COMMITTED" "$RUN" ||
  echo "reproduce_dagger: networks differ from the committed run's (see the header of" \
    "scripts/reproduce_dagger.sh); the success rates above are what to compare"
