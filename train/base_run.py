"""``dualres-train --base RUN --networks N``: a run that retrains the networks N on its own
shards and takes every other network from RUN as it is (DAgger on the recovery branch retrains
the three recovery networks on the policy's own misses: docs/train.md); with ``--fine-tune`` the
networks N start from RUN's weights (DAgger on the approach fine-tunes the slow policy)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from dualres.data.errors import UsageError
from dualres.data.paths import recorded
from dualres.data.protocol.atomic import write_bytes

from .config import TrainConfig, network_specs
from .run_config import is_run_dir

if TYPE_CHECKING:
    from .checkpoint import Checkpoint


def check_base(
    base: Path | None, out: Path, config: TrainConfig, *, fine_tune: bool = False
) -> Path | None:
    """``--base RUN``: a finished run other than ``out``, and ``--networks`` names what to
    retrain (without it every network would train, and nothing would come from RUN);
    ``--fine-tune`` needs it."""
    if base is None:
        if fine_tune:
            raise UsageError(
                "--fine-tune starts the retrained networks from another run's weights: name "
                "it with --base RUN (and the networks with --networks)"
            )
        return None
    base = recorded(base)
    if not is_run_dir(base):
        raise UsageError(f"--base {base}: not a dualres-train run directory (no config.json)")
    if base.resolve() == out.resolve():
        raise UsageError(f"--base {base}: is the run being trained (-o); name another run")
    if not config.networks:
        raise UsageError(
            "--base takes the networks not retrained from another run: name the ones to "
            "retrain with --networks"
        )
    return base


def take_from_base(
    base: Path | None, out: Path, config: TrainConfig, log: Callable[[str], None]
) -> None:
    """Copy ``base``'s checkpoint of every network the run needs but does not train, unless
    ``out`` holds one already (``--resume``); a missing one is an unfinished base run. Every
    copy is checked before any is written, so a refused call leaves nothing behind. Nothing
    without ``--base``."""
    if base is None:
        return
    from .checkpoint import load_checkpoint, save_checkpoint

    retrained = set(network_specs(config))
    ablation = config.to_dict()["ablation"]  # the plain string a checkpoint holds
    copies = []
    for name in network_specs(replace(config, networks=())):
        target = out / "checkpoints" / f"{name}.pt"
        if name in retrained or target.is_file():
            continue
        source = base / "checkpoints" / f"{name}.pt"
        if not source.is_file():
            raise UsageError(f"--base {base}: has no {name}.pt; finish that run first")
        ckpt = load_checkpoint(source)
        trained_under = ckpt.get("config", {}).get("ablation")
        if trained_under != ablation:
            _check_same_network(ckpt, name, config, base)
        copies.append((name, source, target, ckpt, trained_under))
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    for name, source, target, ckpt, trained_under in copies:
        if trained_under == ablation:
            write_bytes(target, source.read_bytes())  # a temporary name, then renamed
            log(f"[{name}] taken from {base} as it is (not retrained)")
        else:  # its weights as they are, recorded under this run's ablation: one policy
            save_checkpoint(target, {**ckpt, "config": {**ckpt["config"], "ablation": ablation}})
            log(
                f"[{name}] taken from {base} as it is (not retrained; trained under "
                f"--ablation {trained_under}, the same network under {ablation})"
            )


# measured on the base run's shards, not chosen by the configuration
_MEASURED_ARGS = ("proprio_stats",)


def _check_same_network(ckpt: Checkpoint, name: str, config: TrainConfig, base: Path) -> None:
    """A network trained under another ablation (a Table I row that keeps it) must be the one
    this ablation builds (inputs, trunk, rows, head, sizes); one the ablation changes has to be
    retrained."""
    from .networks import model_args

    args = ckpt["model_args"]
    theirs = {k: v for k, v in args.items() if k not in _MEASURED_ARGS}
    shapes = {k: (int(v[0]), int(v[1])) for k, v in args["image_shapes"].items()}
    spec = network_specs(replace(config, networks=()))[name]
    if dict(model_args(spec, int(args["in_channels"]), shapes, config)) != theirs:
        raise UsageError(
            f"--base {base}: its {name} network is not the one --ablation {config.ablation} "
            f"builds (its inputs or sizes differ); retrain it: add {name} to --networks"
        )
