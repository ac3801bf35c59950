"""``dualres-train SHARDS -o RUN``: train the dual-resolution policy's networks.

Multi-process: ``torchrun --nproc_per_node 2 -m dualres.train.cli_train SHARDS -o RUN`` (gloo on CPU).
"""

from __future__ import annotations

import argparse
import contextlib
import shlex
import shutil
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from dualres.data.cli.args import (
    add_force,
    add_json,
    add_out,
    add_quiet,
    command_parser,
    print_wrote,
)
from dualres.data.cli.interrupt import interruptible, kept_in
from dualres.data.errors import DualresError, UsageError
from dualres.data.paths import recorded
from dualres.data.protocol.atomic import OutputLock, remove_stale_temps, user_error

from .base_run import check_base, take_from_base
from .config import ABLATIONS, KNOWN_NETWORKS, TrainConfig
from .overrides import apply_overrides
from .presets import DEFAULT_PRESET, PRESETS, preset_config
from .run_config import RunConfig, is_run_dir, load_run_config, run_config_path

if TYPE_CHECKING:
    from dualres.data.jsontypes import JsonValue

    from .data import SampleSource
    from .progress import Progress
    from .records import TrainMetrics

# torch (the trainer, the data, the checkpoints) is imported when training starts, so that
# --help and a wrong argument answer at once

PROG = "dualres-train"
RUNS_DIR = "runs"  # the default output's folder, under the working directory


DESCRIPTION = """\
Train the eight networks of the dual-resolution policy (or an ablation's) on the shards written by
dualres-export; keep each network's best validation epoch (docs/train.md).

multi-process (DDP; gloo on CPU, nccl on CUDA):

  torchrun --nproc_per_node 2 -m dualres.train.cli_train SHARDS -o RUN"""


def _per_preset(field: str) -> str:
    """``proposed 8, paper 30, quick 3``: a config field's run-wide value under each preset."""
    values = {name: getattr(p.config, field) for name, p in PRESETS.items()}
    return ", ".join(f"{name} {'none' if v is None else v}" for name, v in values.items())


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        PROG,
        DESCRIPTION,
        examples=(
            "dualres-train shards/",
            "dualres-train shards/ -o runs/paper --preset paper --resume",
        ),
    )
    p.add_argument("shards", type=Path, metavar="SHARDS", help="shard directory (dualres-export)")
    add_out(
        p,
        f"run directory to write (default: {RUNS_DIR}/PRESET, e.g. {RUNS_DIR}/{DEFAULT_PRESET})",
        metavar="RUN",
        old=("--output",),
    )
    presets = "; ".join(f"{name}: {p.summary}" for name, p in PRESETS.items())
    p.add_argument(
        "--preset",
        default=DEFAULT_PRESET,
        choices=list(PRESETS),
        help=f"the training recipe. {presets}. Default: {DEFAULT_PRESET}, the recipe that "
        "works here (docs/train.md lists its departures from the paper)",
    )
    p.add_argument(
        "--ablation",
        default="proposed",
        metavar="NAME",
        help=f"Table I variant: {', '.join(ABLATIONS)} (default: %(default)s)",
    )
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="torch device")
    _add_budget_options(p)
    _add_run_options(p)
    return p


def _add_budget_options(p: argparse.ArgumentParser) -> None:
    """How long each network trains, and on how many threads: the preset's unless given."""
    p.add_argument(
        "--epochs",
        type=int,
        default=None,
        metavar="N",
        help="passes over every network's samples, for every network (default: the preset's: "
        f"{_per_preset('epochs')}; proposed trains gaze, slow and gaze_refine 20)",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=None,
        metavar="N",
        help=f"samples per optimisation step (default: the preset's: {_per_preset('batch_size')})",
    )
    p.add_argument(
        "--max-batches",
        type=int,
        default=None,
        metavar="N",
        help="cap on optimisation steps per network and epoch, 0: no cap (default: the "
        f"preset's: {_per_preset('max_train_batches')})",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        metavar="N",
        help="torch CPU threads (default: the preset's: proposed 1, whose networks' floating-point "
        "results depend on it; the others torch's choice, one per core)",
    )
    p.add_argument(
        "--fovea-jitter-scale",
        type=float,
        default=None,
        metavar="X",
        help="multiply the gaze-residual displacements of the fovea crops by X "
        "(default: the config's 1.0; 0 crops at the recorded gaze)",
    )


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Which networks, single config fields, and what happens to an existing RUN."""
    p.add_argument(
        "--networks",
        default=None,
        metavar="NAMES",
        help="comma-separated subset of networks to train, of: "
        f"{', '.join(KNOWN_NETWORKS)} (default: all the ablation needs)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        dest="overrides",
        help="set one training config field (train/config.py) for every network, e.g. --set "
        "gripper_labels=grasp_window --set proprio_networks=slow,gripper, or one network's "
        "epochs, lr_schedule or early_stopping_patience: --set slow.epochs=30; repeatable",
    )
    p.add_argument(
        "--reuse",
        type=Path,
        default=None,
        metavar="RUN",
        help="take every network that is identical in another run on the same shards "
        "(network, rows, config) from it instead of training it again (default: none)",
    )
    p.add_argument(
        "--base",
        type=Path,
        default=None,
        metavar="RUN",
        help="with --networks: take every other network from RUN as it is (trained on RUN's "
        "shards), so that a run retrains some networks on new data (DAgger: docs/train.md) "
        "(default: none)",
    )
    p.add_argument(
        "--fine-tune",
        action="store_true",
        help="with --base: the networks retrained here start from RUN's weights (and keep its "
        "action normalisation) instead of a fresh initialisation (DAgger on the approach: "
        "docs/train.md)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume",
        action="store_true",
        help="keep the networks already trained in RUN, train the rest",
    )
    add_force(mode, "delete RUN's outputs and start over")
    add_json(p, "the metrics (metrics.json)")
    p.add_argument(
        "--verify", action="store_true", help="check every shard's sha256 against the manifest"
    )
    p.add_argument("--wait", action="store_true", help="wait for another run writing RUN to finish")
    add_quiet(p)


def prepare_run_dir(
    run: Path, config: TrainConfig, *, resume: bool, force: bool, rank: int
) -> None:
    """Refuse to overwrite a run unless asked; with --resume the configs must agree.
    Temporary files of a killed run are deleted first: a run killed while it wrote its first
    config.json leaves an empty RUN, a new run."""
    config_path = run_config_path(run)
    if rank == 0:
        for folder in (run, run / "checkpoints"):
            remove_stale_temps(folder)
    exists = run.exists() and any(run.iterdir())
    if exists and not config_path.is_file():
        raise UsageError(
            f"{run}: exists and is not a dualres-train run (no config.json), so neither --resume "
            "nor --force applies; choose another -o"
        )
    if exists and not (resume or force):
        raise UsageError(
            f"{run}: run directory exists; pass --resume to continue it or --force to start over"
        )
    if exists and resume:
        _check_resume(run, config, rank)
    if rank == 0:
        if exists and force:
            _delete_run(run)
        run.mkdir(parents=True, exist_ok=True)


def _check_resume(run: Path, config: TrainConfig, rank: int) -> None:
    """--resume: the architecture must be the run's; other training options may differ, and a
    warning says which."""
    from .checkpoint import config_difference

    config_path = run_config_path(run)
    if not config_path.is_file():
        raise UsageError(f"{run}: --resume needs a run directory with config.json")
    saved, given = load_run_config(run).config, config.to_dict()
    diff = config_difference(saved, given)
    if diff is not None:
        raise UsageError(
            f"{config_path}: the run was trained with another configuration "
            f"({diff}); use --force to start over or another -o"
        )
    changed = training_differences(saved, given)
    if changed and rank == 0 and _still_to_train(run, config):
        print(
            f"dualres-train: warning: {config_path}: this command's training options differ "
            f"from the run's ({'; '.join(changed)}); the networks still to train follow this "
            "command, those already trained keep theirs (each checkpoint records its own). "
            "To continue the run as it was, give its options again",
            file=sys.stderr,
        )


def _still_to_train(run: Path, config: TrainConfig) -> bool:
    """Some network this command names has no finished checkpoint in ``run`` (only then do the
    command's training options matter)."""

    from .config import network_specs

    return any(not (run / "checkpoints" / f"{n}.pt").is_file() for n in network_specs(config))


def training_differences(
    saved: Mapping[str, JsonValue], given: Mapping[str, JsonValue]
) -> list[str]:
    """The fields other than the architecture's (which must agree) and the ones --resume may
    change (networks, threads, workers, notes) where a run's config and a command's differ; a
    field the run's config lacks (a run older than it) had its default."""
    from .checkpoint import ARCH_FIELDS, PROGRESS_IGNORED, config_difference

    saved = {**TrainConfig().to_dict(), **saved}
    fields = sorted((set(saved) | set(given)) - set(ARCH_FIELDS) - set(PROGRESS_IGNORED))
    found = (config_difference(saved, given, (name,)) for name in fields)
    return [d for d in found if d is not None]


def _delete_run(run: Path) -> None:
    """Delete a run directory, config.json last: a killed --force leaves a dualres run."""
    for child in run.iterdir():
        if child.is_dir():
            shutil.rmtree(child)
        elif child != run_config_path(run):
            child.unlink()
    shutil.rmtree(run)


def default_run(args: argparse.Namespace) -> Path:
    """Where a run goes without ``-o``: ``runs/<preset>`` under the working directory."""
    return Path(RUNS_DIR) / str(args.preset)


@interruptible(
    PROG, build_parser, kept_in("the networks finished so far, in {out}/", default=default_run)
)
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    if args.out is None:
        args.out = default_run(args)
        print(f"{PROG}: writing the run to {args.out}/ (-o RUN to choose)", file=sys.stderr)
        argv = [*argv, "-o", str(args.out)]
    with contextlib.ExitStack() as held:  # the run directory's lock, for the whole run
        return _main(args, held, resume_fix(argv))


def resume_fix(argv: list[str]) -> str:
    """How to finish a run that failed once its cause is gone (a full disk): the same command
    with ``--resume`` (a plain rerun refuses a started run; ``--force`` would start over)."""
    kept = [arg for arg in argv if arg not in ("--force", "--resume")]
    return f"continue it with `{shlex.join([PROG, *kept, '--resume'])}`"


def _remove_if_empty(run: Path | None) -> None:
    """Remove a run directory this run made (None: it made none) when it holds no file (a run
    refused or failed before it wrote anything); a folder with any file in it is left as it is."""
    if run is None or any(p.is_file() for p in run.rglob("*")):
        return
    for folder in sorted((p for p in run.rglob("*") if p.is_dir()), reverse=True):
        with contextlib.suppress(OSError):
            folder.rmdir()
    with contextlib.suppress(OSError):
        run.rmdir()


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """The preset, then the options (for every network), then ``--set`` in the order given."""
    networks = tuple(n for n in (args.networks or "").split(",") if n)
    config = preset_config(
        args.preset,
        ablation=args.ablation,
        epochs=args.epochs,
        batch_size=args.batch_size,
        threads=args.threads,
        max_train_batches=args.max_batches,
        networks=networks or None,
        fovea_jitter_scale=args.fovea_jitter_scale,
    )
    return apply_overrides(config, args.overrides)


def _main(args: argparse.Namespace, held: contextlib.ExitStack, rerun: str) -> int:
    made_run: Path | None = None  # RUN/ once this run made it: removed if it fails before writing
    try:
        config = resolve_config(args)
        from ._network_setup import OtherRuns
        from ._setup import resolve_device, setup_distributed, write_json
        from .data import ShardSource
        from .trainer import train

        device = resolve_device(args.device)
        shards, out = recorded(args.shards), recorded(args.out)  # as reports record them
        source = ShardSource(shards)
        if args.reuse is not None and not is_run_dir(args.reuse):
            raise UsageError(
                f"--reuse {args.reuse}: not a dualres-train run directory (no config.json); "
                "name a run trained on the same shards"
            )
        base = check_base(args.base, out, config, fine_tune=args.fine_tune)
        _check_source(source, config, verify=args.verify)
        rank, world, _ = setup_distributed(device)
        if rank == 0:
            held.enter_context(OutputLock(out, wait=args.wait))
            made_run = None if out.exists() else out
        prepare_run_dir(out, config, resume=args.resume, force=args.force, rank=rank)
        if world > 1:
            import torch.distributed as dist

            dist.barrier()
        progress = _announce_plan(source, config, args) if rank == 0 else None
        saved = RunConfig.for_run(
            config, args.preset, shards, source.manifest, base=base, fine_tune=args.fine_tune
        )
        if rank == 0:
            take_from_base(base, out, config, _log(args.quiet))
            saved = saved.with_networks(out, config)  # every network's settings
            write_json(run_config_path(out), saved.to_json())
        metrics = train(
            source,
            config,
            out,
            device=args.device,
            resume=args.resume,
            other=OtherRuns(reuse=args.reuse, start=base if args.fine_tune else None),
            log=_log(args.quiet),
            progress=progress,
        )
        figures = _figures(metrics, out) if rank == 0 else []
    except (DualresError, OSError) as caught:
        _remove_if_empty(made_run)
        err = user_error(caught, rerun=rerun)
        for line in str(err).splitlines():
            print(f"dualres-train: error: {line}", file=sys.stderr)
        return err.exit_code
    if rank == 0:
        from .tables import training_table

        if args.json:  # metrics.json as written: strict JSON (NaN -> null)
            print((out / "metrics.json").read_text().rstrip())
        else:
            print(training_table(metrics))
        print_wrote(
            f"{out}/checkpoints/",
            out / "metrics.json",
            run_config_path(out),
            *figures,
            json=args.json,
        )
    return 0


def _check_source(source: SampleSource, config: TrainConfig, *, verify: bool) -> None:
    """The shards exist, match their manifest (with ``verify`` their sha256 too) and suit the
    config; before RUN/ exists, so that a mismatch leaves nothing behind."""
    from dualres.data.shards import columns as S
    from dualres.data.shards.files import check_shards
    from dualres.data.shards.manifest import NO_DIGEST

    from ._setup import check_manifest

    manifest = source.manifest
    check_shards(Path(source.origin), manifest.shards, checksums=verify, columns=manifest.columns)
    check_manifest(source, config)
    for split in ("train", "val"):  # every record batch read once: a damaged one is one line
        source.dataset(split, [S.IS_FAST])
    if verify and not manifest.digest:
        print(
            f"dualres-train: warning: {source.origin}/manifest.json: {NO_DIGEST}", file=sys.stderr
        )


def _log(quiet: bool) -> Callable[[str], None]:
    """The trainer's lines on stderr; with --quiet only its warnings."""

    def log(line: str) -> None:
        if not quiet or "warning" in line:
            print(line, file=sys.stderr, flush=True)

    return log


def _announce_plan(
    source: SampleSource, config: TrainConfig, args: argparse.Namespace
) -> Progress | None:
    """Say what training will do and how long it takes here; the per-epoch ETA's state."""
    from dualres.data.shards import columns as S

    from .data import LABEL_COLUMNS, read_columns
    from .progress import Progress, plan_lines, plan_run

    labels = {s: read_columns(source.dataset(s, list(LABEL_COLUMNS))) for s in ("train", "val")}
    if len(labels["train"].get(S.IS_FAST, [])) == 0:
        return None  # the trainer says the split is empty
    from .config import network_specs
    from .macs import larger_inputs_gmacs

    gmacs = larger_inputs_gmacs(source, config)
    plans = plan_run(network_specs(config), labels, config, gmacs)
    if not args.quiet:
        for line in plan_lines(plans, config, args.preset):
            print(line, file=sys.stderr)
    return Progress(plans)


def _figures(metrics: TrainMetrics, out: Path) -> list[Path]:
    """RUN/training_curves.png (train/plots.py)."""
    from .plots import training_curves_png

    path = out / "training_curves.png"
    training_curves_png(metrics, path)
    return [path]


if __name__ == "__main__":
    sys.exit(main())
