"""The hand in the needle eye's frame per step (across, insertion, up; mm), with the branch and
P(failure): python track.py ROLLOUT [FROM TO]
"""
import json, sys
import numpy as np
from mcap.reader import make_reader
from dualres.data.io.episode import load_episode
from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
p = sys.argv[1]; a, b = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (0, 10**6)
rows = []
with open(p, "rb") as f:
    for _, _, msg in make_reader(f).iter_messages(topics=["/rollout/branch"]):
        rows.append(json.loads(msg.data))
ep = load_episode(p)
env = NeedleThreadingEnv(SimConfig(render=False)); env.reset(int(ep.metadata.seed)); c, R = env.eye_frame(); env.close()
local = (ep.ee_position - c) @ R  # x across, y insertion, z up
for k in range(max(a, 0), min(b, len(rows))):
    d = rows[k]
    print(k, d["branch"], "%.2f" % d["recovery_prob"], "hand-eye across %6.1f ins %6.1f up %6.1f mm" % tuple(local[k] * 1000), "grip %.0f" % ep.gripper_command[k])
