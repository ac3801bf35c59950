#!/usr/bin/env bash
# copy the pass's reports, probes and the changed networks' metrics into docs/results/issue17_pass6/
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export PATH="$PWD/.venv/bin:$PATH" MUJOCO_GL=egl
D=docs/results/issue17_pass6
net() { python -c "import json,sys; m=json.load(open('$1/metrics.json'))['networks']; print(json.dumps({k: m[k] for k in sys.argv[1:]}, indent=1))" "${@:2}"; }
one() {  # $1 run, $2 eval folder, $3 name in docs
  local R=work/runs/$1 O=$D/$3
  mkdir -p $O
  cp $R/$2/report.json $O/eval_report.json
  python scripts/probe_gaze.py $R/$2/rollouts > $O/probe_gaze.txt 2>/dev/null
  python scripts/probe_rollout.py $R/$2/rollouts/*.mcap > $O/probe_rollout.txt 2>/dev/null
}
one d480r eval_jpeg_r1 d480r_refine1
one d480r eval_jpeg_r2 d480r_refine2
one d480rp eval_jpeg d480rp
one d480rps eval_jpeg d480rps
net work/runs/d480r gaze_refine > $D/d480r_refine2/networks_metrics.json
net work/runs/d480rp gripper > $D/d480rp/networks_metrics.json
net work/runs/d480rps gripper > $D/d480rps/networks_metrics.json
net work/runs/d480rs slow > $D/d480rps/slow_metrics.json
for g in d480gc d480g15; do mkdir -p $D/$g; net work/runs/$g gripper > $D/$g/networks_metrics.json; done
mkdir -p $D/committed
python scripts/probe_gaze.py models/proposed/eval/rollouts > $D/committed/probe_gaze.txt 2>/dev/null
python scripts/probe_rollout.py models/proposed/eval/rollouts/*.mcap > $D/committed/probe_rollout.txt 2>/dev/null
python scripts/probe_rollout.py models/proposed/eval_oracle/rollouts/*.mcap > $D/committed/probe_rollout_oracle.txt 2>/dev/null
for t in t1_nrsp t1_nas; do if [ -f work/runs/$t/eval/report.json ]; then mkdir -p $D/$t; cp work/runs/$t/eval/report.json $D/$t/eval_report.json; python scripts/probe_rollout.py work/runs/$t/eval/rollouts/*.mcap > $D/$t/probe_rollout.txt 2>/dev/null; fi; done
[ -f work/runs/t1_nas/metrics.json ] && net work/runs/t1_nas slow > $D/t1_nas/networks_metrics.json || true
echo collected
mkdir -p $D/d480gL; cp work/runs/d480gL/eval/report.json $D/d480gL/eval_report.json
python scripts/probe_rollout.py work/runs/d480gL/eval/rollouts/*.mcap > $D/d480gL/probe_rollout.txt 2>/dev/null
net work/runs/d480gL gripper > $D/d480gL/networks_metrics.json
echo collected gL
