"""Copy a run as another ablation whose networks it shares (what dualres-train --reuse does per
network, for a run assembled from calls with different epoch options): every checkpoint the
ablation needs, its config's ablation renamed; config.json likewise."""
import json, shutil, sys
from dataclasses import replace
from pathlib import Path
from dualres.train.checkpoint import load_checkpoint, save_checkpoint
from dualres.train.config import TrainConfig, network_specs

src, dst, ablation = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
drop = set(sys.argv[4].split(",")) if len(sys.argv) > 4 else set()
doc = json.loads((src / "config.json").read_text())
cfg = TrainConfig.from_dict({**doc["config"], "ablation": ablation, "networks": ()})
(dst / "checkpoints").mkdir(parents=True, exist_ok=True)
for name in network_specs(cfg):
    if name in drop or not (src / "checkpoints" / f"{name}.pt").is_file():
        continue
    ckpt = load_checkpoint(src / "checkpoints" / f"{name}.pt")
    ckpt["config"] = {**ckpt["config"], "ablation": ablation}
    save_checkpoint(dst / "checkpoints" / f"{name}.pt", ckpt)
doc["config"]["ablation"] = ablation
(dst / "config.json").write_text(json.dumps(doc, indent=2))
shutil.copy(src / "metrics.json", dst / "metrics.json")
print(sorted(p.name for p in (dst / "checkpoints").iterdir()))
