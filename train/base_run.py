"""``dualres-train --base RUN --networks N``: a run that retrains the networks N on its own
shards and takes every other network from RUN as it is (DAgger on the recovery branch retrains
the three recovery networks on the policy's own misses: docs/train.md); with ``--fine-tune`` the
networks N start from RUN's weights (DAgger on the approach fine-tunes the slow policy)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from dualres.data.errors import UsageError
from dualres.data.paths import recorded
from dualres.data.protocol.atomic import write_bytes

from .config import TrainConfig, network_specs
from .run_config import is_run_dir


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
    ``out`` holds one already (``--resume``); a missing one is an unfinished base run. Nothing
    without ``--base``."""
    if base is None:
        return
    retrained = set(network_specs(config))
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    for name in network_specs(replace(config, networks=())):
        target = out / "checkpoints" / f"{name}.pt"
        if name in retrained or target.is_file():
            continue
        source = base / "checkpoints" / f"{name}.pt"
        if not source.is_file():
            raise UsageError(f"--base {base}: has no {name}.pt; finish that run first")
        trained_under = _ablation_of(source)
        if trained_under == config.ablation:
            write_bytes(target, source.read_bytes())  # a temporary name, then renamed
            log(f"[{name}] taken from {base} as it is (not retrained)")
        else:
            _take_under_ablation(source, target, name, config, base)
            log(
                f"[{name}] taken from {base} as it is (not retrained; trained under "
                f"--ablation {trained_under}, the same network under {config.ablation})"
            )


def _ablation_of(path: Path) -> object:
    from .checkpoint import load_checkpoint

    return load_checkpoint(path).get("config", {}).get("ablation")


# measured on the base run's shards, not chosen by the configuration
_MEASURED_ARGS = ("proprio_stats",)


def _take_under_ablation(
    source: Path, target: Path, name: str, config: TrainConfig, base: Path
) -> None:
    """Copy a network trained under another ablation (a Table I row that keeps it): its weights
    as they are, its config recorded under this run's ablation so that the run loads as one
    policy. It must be the network this ablation builds (inputs, trunk, rows, head, sizes);
    one the ablation changes has to be retrained."""
    from .checkpoint import load_checkpoint, save_checkpoint
    from .networks import model_args

    ckpt = load_checkpoint(source)
    args = ckpt["model_args"]
    theirs = {k: v for k, v in args.items() if k not in _MEASURED_ARGS}
    shapes = {k: (int(v[0]), int(v[1])) for k, v in args["image_shapes"].items()}
    spec = network_specs(replace(config, networks=()))[name]
    if dict(model_args(spec, int(args["in_channels"]), shapes, config)) != theirs:
        raise UsageError(
            f"--base {base}: its {name} network is not the one --ablation {config.ablation} "
            f"builds (its inputs or sizes differ); retrain it: add {name} to --networks"
        )
    ablation = config.to_dict()["ablation"]  # the plain string a checkpoint holds
    save_checkpoint(target, {**ckpt, "config": {**ckpt["config"], "ablation": ablation}})
