"""A bridge between dualres logs and LeRobot datasets, both ways (docs/lerobot.md).

- :mod:`.layout`: the one home of the LeRobotDataset on-disk format (v3.0 written, v2.1 and
  v3.0 read): paths, ``meta/info.json``, the features dualres writes, version checks.
- :mod:`.video`: MP4 encoding and decoding with PyAV (the only module that imports ``av``).
- :mod:`.stats`: per-feature statistics the way LeRobot computes them.
- :mod:`.feature_map`: the TOML feature map (which feature is which contract role).
- :mod:`.export`: contract logs + sidecars -> a LeRobotDataset v3.0 directory.
- :mod:`.importer`: a LeRobotDataset (v2.1 or v3.0) -> one contract log per episode.
- :mod:`.cli_import`: ``dualres-import lerobot DATASET -o LOGS``; ``dualres-export --format
  lerobot`` dispatches to :func:`.export.run_lerobot_export`.

The folder is ``lerobot_bridge/`` (installed as ``dualres.lerobot``), not ``lerobot/``: a
top-level folder named ``lerobot`` would shadow the real ``lerobot`` package for any script run
from the repository root. It imports ``dualres.data`` and ``dualres.annotate`` (the sidecars),
never the ``lerobot`` package: the project's tests run without it (scripts/check_lerobot.sh
checks against the real one).
"""
