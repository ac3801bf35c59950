"""P(failure) over dualres-eval rollouts, per trial: python recovery_prob.py ROLLOUT_DIR

The maximum, the 99th percentile, and the steps above 0.05 / 0.1 / 0.2 of each rollout's
/rollout/branch recovery_prob, beside whether it threaded (T) and the branches it ran.
"""
import json, sys
from pathlib import Path
import numpy as np
from mcap.reader import make_reader
from dualres.data.io.reader import LogReader

for p in sorted(Path(sys.argv[1]).glob("*.mcap")):
    with LogReader(p) as r:
        kinds = [e.kind for e in r.events()]
    rows = []
    with open(p, "rb") as f:
        for _, _, msg in make_reader(f).iter_messages(topics=["/rollout/branch"]):
            rows.append(json.loads(msg.data))
    pr = np.array([d["recovery_prob"] for d in rows])
    br = [d.get("branch") for d in rows]
    print(p.name[:24], "T" if "success" in kinds else "-", len(pr), "max %.3f p99 %.3f n>.05 %3d n>.1 %3d n>.2 %3d argmax %d" % (pr.max(), np.quantile(pr, .99), (pr > .05).sum(), (pr > .1).sum(), (pr > .2).sum(), pr.argmax()), sorted(set(map(str, br))))
