"""``RUN/config.json``, what a dualres-train run was made with, as one type with one loader.

``dualres-train`` writes it (:meth:`RunConfig.for_run`); ``--resume`` and ``--reuse`` of a later
training call and ``dualres-eval`` read it with :func:`load_run_config`, never as raw JSON.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from dualres.data.errors import ContractError, LogReadError
from dualres.data.jsontypes import JsonObject
from dualres.data.paths import recorded
from dualres.data.shards.manifest import Manifest

from .config import TrainConfig, network_specs

RUN_CONFIG_NAME = "config.json"
# the manifest fields a run keeps beside its own configuration (where its shards came from)
MANIFEST_EXCERPT = ("variant", "labels", "tool_version", "created_utc", "split", "rows")


@dataclass(frozen=True)
class RunConfig:
    config: JsonObject = field(default_factory=dict)  # TrainConfig.to_dict() of the run's
    # last dualres-train call
    preset: str | None = None  # the preset that call started from (dualres.train.presets)
    shards: str | None = None  # the shard directory, relative to the working directory when
    # under it (dualres.data.paths.recorded; older runs recorded it resolved)
    shard_manifest: JsonObject = field(default_factory=dict)  # MANIFEST_EXCERPT of it
    training_seeds: list[int] = field(default_factory=list)  # simulator seeds of the export
    frame_size: list[int] | None = None  # (width, height) of the logs; None when unrecorded
    networks: dict[str, JsonObject] = field(default_factory=dict)  # network -> the config
    # it was trained with, read from its checkpoint (an earlier call's networks included)
    base: str | None = None  # dualres-train --base: the run the networks not trained here
    # come from (its shards, its training seeds)
    fine_tuned: list[str] | None = None  # --fine-tune: the networks trained here from base's
    # weights (None: every network trained here started fresh)

    def based_on(self, base: Path) -> RunConfig:
        """This record for a run that takes its other networks from ``base``: the training
        seeds are both runs' (no evaluation may use either)."""
        theirs = load_run_config(base, need_config=False)
        seeds = sorted({*self.training_seeds, *theirs.training_seeds})
        return replace(self, base=str(base), training_seeds=seeds)

    @classmethod
    def for_run(
        cls,
        config: TrainConfig,
        preset: str | None,
        shards: Path,
        manifest: Manifest,
        *,
        base: Path | None = None,
        fine_tune: bool = False,
    ) -> RunConfig:
        doc = manifest.to_json()
        made = cls(
            config=config.to_dict(),
            preset=preset,
            shards=str(recorded(shards.resolve())),
            shard_manifest={k: doc[k] for k in MANIFEST_EXCERPT},
            training_seeds=manifest.training_seeds,
            frame_size=manifest.geometry.frame_size,
        )
        if base is None:
            return made
        fine_tuned = sorted(network_specs(config)) if fine_tune else None
        return replace(made.based_on(base), fine_tuned=fine_tuned)

    def with_networks(self, run_dir: Path, config: TrainConfig) -> RunConfig:
        """This record with every network's own config: as its checkpoint holds it for one
        already trained in ``run_dir`` (an earlier call's, or one ``--resume`` keeps), else as
        ``config`` will train it. Known before training, so config.json is written once."""
        from .checkpoint import load_checkpoint

        planned = network_specs(config)
        networks = {}
        for name in network_specs(replace(config, networks=())):
            path = run_dir / "checkpoints" / f"{name}.pt"
            if path.is_file():
                networks[name] = dict(load_checkpoint(path).get("config", {}))
            elif name in planned:
                networks[name] = config.for_network(name).to_dict()
        return replace(self, networks=networks)

    def train_config(self) -> TrainConfig:
        return TrainConfig.from_dict(self.config)

    def to_json(self) -> JsonObject:
        return asdict(self)


def run_config_path(run_dir: Path) -> Path:
    return run_dir / RUN_CONFIG_NAME


def is_run_dir(run_dir: Path) -> bool:
    return run_config_path(run_dir).is_file()


def load_run_config(run_dir: Path, *, need_config: bool = True) -> RunConfig:
    """Read ``RUN/config.json``; one line naming the file and the fix when it cannot be used.
    ``need_config=False``: a file without the training configuration is accepted (``--reuse``
    asks only which shards the run trained on)."""
    path = run_config_path(run_dir)
    if not Path(run_dir).exists():
        raise LogReadError(
            f"{run_dir}: does not exist; name a run directory written by dualres-train"
        )
    if not path.is_file():
        raise LogReadError(
            f"{run_dir}: no {RUN_CONFIG_NAME}, so this is not a dualres-train run "
            "directory; train one with dualres-train SHARDS -o RUN"
        )
    try:
        doc = json.loads(path.read_text())
        known = {k: doc[k] for k in RunConfig.__dataclass_fields__ if k in doc}
        run = RunConfig(**known)
    except (OSError, ValueError, TypeError) as exc:
        raise ContractError(f"{path}: unreadable run configuration ({exc}); train again") from exc
    if not isinstance(run.config, dict) or (need_config and not run.config):
        raise ContractError(f"{path}: no training configuration in it; train again")
    return run


__all__ = ["RUN_CONFIG_NAME", "RunConfig", "is_run_dir", "load_run_config", "run_config_path"]
