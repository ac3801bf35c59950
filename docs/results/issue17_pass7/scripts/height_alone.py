"""How well the hand's height alone (the pose's z, m) separates the gripper's grasp-window
labels on the open rows of an export: python height_alone.py SHARDS (issue 17, seventh pass)."""
import sys
import numpy as np
from dualres.data.shards.dataset import ShardDataset
from dualres.data.shards import columns as S
from dualres.train.phases import grasp_window, close_onsets
for split in ("train","val"):
    ds = ShardDataset(sys.argv[1], split, [S.EPISODE_INDEX, S.STEP, S.GRIPPER, S.PROPRIO, S.IS_FAILURE, S.GRIPPER_STATE], exclude_failure=True)
    L = {c: ds.labels(c) for c in ds.columns}
    cmd = L[S.GRIPPER].astype(np.float32)
    w = grasp_window(L[S.EPISODE_INDEX], L[S.STEP], cmd, L[S.PROPRIO], radius_m=0.003)
    y = np.where(w, 1.0, cmd)
    openr = L[S.GRIPPER_STATE] < 0.5
    z = L[S.PROPRIO][:,2]*1000
    on = close_onsets(L[S.EPISODE_INDEX], L[S.STEP], cmd)
    print(split, "rows", len(y), "open rows", openr.sum(), "positives among open", y[openr].sum(), "onsets", len(on), "z at onset pct", np.percentile(z[on],[0,5,50,95,100]).round(2))
    for thr in (1.7, 2.0, 2.5, 3.0, 4.0):
        pred = z < thr
        m = openr
        tp = (pred & (y>0.5) & m).sum(); fp = (pred & (y<0.5) & m).sum(); fn = (~pred & (y>0.5) & m).sum()
        print(f"  z<{thr}mm: tp {tp} fp {fp} fn {fn}")
