"""``dualres-export LOG... -o SHARDS``: annotated logs -> training shards (see docs/export.md)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from dualres.data.cli.args import (
    add_force,
    add_jobs,
    add_json,
    add_out,
    add_quiet,
    add_topics,
    command_parser,
    load_topics,
    print_wrote,
    resolve_jobs,
    show_bar,
)
from dualres.data.cli.interrupt import interruptible
from dualres.data.errors import EXIT_OK, DualresError
from dualres.data.protocol.atomic import user_error
from dualres.data.shards import columns as S
from dualres.data.shards.manifest import MANIFEST_NAME, Rows
from dualres.data.shards.variants import VariantName
from dualres.lerobot.export_options import add_lerobot_arguments

from .config import GazeOutside
from .export import ENGINES, GAZE_OUTSIDE, ExportConfig, ExportSummary, run_export

PROG = "dualres-export"


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        PROG,
        "Export annotated logs (run dualres-annotate first) to Arrow training shards with a "
        "manifest.json; the previous export survives a failed run (docs/export.md).",
        examples=(
            "dualres-export logs/ --annotations annotations/ -o shards/",
            "dualres-export logs/ --annotations annotations/ --format lerobot -o dataset/",
        ),
    )
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG|DIR|GLOB",
        help="episode logs (.mcap), directories (searched for *.mcap) or glob patterns",
    )
    add_out(p, "export directory", metavar="SHARDS", required=True)
    p.add_argument(
        "--format",
        choices=("shards", "lerobot"),
        default="shards",
        help="dualres training shards, or a LeRobotDataset v3.0 directory (docs/lerobot.md)",
    )
    p.add_argument(
        "--annotations",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the sidecars are (default: annotations/ beside each log)",
    )
    _add_sample_options(p, ExportConfig())
    _add_run_options(p)
    add_lerobot_arguments(p)
    return p


def _add_sample_options(p: argparse.ArgumentParser, defaults: ExportConfig) -> None:
    """What a sample holds: the variant, the split, the gaze rules, the fovea's context."""
    p.add_argument(
        "--variant",
        choices=[v.value for v in VariantName],
        default=defaults.variant,
        help="sample content, the Table I ablations (default: %(default)s)",
    )
    p.add_argument(
        "--val-fraction",
        type=float,
        default=defaults.val_fraction,
        metavar="X",
        help="share of episodes in the validation split (default: %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=defaults.seed,
        metavar="N",
        help="seed of the episode split (default: %(default)s)",
    )
    p.add_argument(
        "--max-gaze-hold",
        type=int,
        default=defaults.max_gaze_hold_steps,
        metavar="N",
        help="steps a blink may hold the last valid gaze; longer blinks drop the step "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--gaze-outside",
        choices=GAZE_OUTSIDE,
        default=defaults.gaze_outside,
        help="gaze outside the frame: refuse the log, or treat it as a blink "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--max-shard-mb",
        type=int,
        default=defaults.max_shard_bytes >> 20,
        metavar="N",
        help="largest shard file, MiB (default: %(default)s)",
    )
    p.add_argument(
        "--fovea-margin",
        type=int,
        default=S.FOVEA_MARGIN_PX,
        metavar="N",
        help="keep this many px of context around each fovea so that dualres-train can cut "
        "crops displaced around the gaze, for a policy that tolerates gaze error (default "
        "%(default)s; 0: the fovea only, smaller shards)",
    )
    p.add_argument(
        "--state",
        action="store_true",
        help="also carry the simulator's privileged state (/sim/state, dualres-sim record "
        "--state) as the sim_state column, for the state rung R2 and auxiliary losses",
    )
    p.add_argument(
        "--after-takeover",
        action="store_true",
        help="leave out the steps before a log's takeover event (another driver's, a policy's: "
        "dualres-eval --takeover approach), so that every row is the operator's; logs "
        "without one are exported whole",
    )
    p.add_argument(
        "--reduced-decode",
        action="store_true",
        help="--variant periphery: decode JPEGs at 1/8 size (libjpeg DCT scaling) before "
        "resizing; faster, pixels differ slightly",
    )


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """How the run goes: workers, engine, what it replaces, what it prints, the lock."""
    add_jobs(p, "export the logs")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="local",
        help="local process pool, or Ray (RAY_ADDRESS or a local instance)",
    )
    add_force(p, "replace an existing, different export in SHARDS")
    add_topics(p)
    add_json(p, "the summary (manifest counts and the paths written)")
    add_quiet(p)
    p.add_argument(
        "--wait", action="store_true", help="wait for another run writing SHARDS to finish"
    )


def _json_summary(summary: ExportSummary, manifest_path: Path) -> dict[str, object]:
    m = summary.manifest
    return {
        "out_dir": str(summary.out_dir),
        "manifest": str(manifest_path),
        "up_to_date": summary.up_to_date,
        "variant": m.variant,
        "rows": asdict(m.rows) if m.rows else None,
        "episodes": len(m.episodes),
        "val_episodes": len(m.split.val) if m.split else 0,
        "shards": len(m.shards),
        "dropped": m.dropped,
        "exported": summary.exported,
        "reused": summary.reused,
        "seconds": summary.seconds,
    }


def _kept(args: argparse.Namespace | None) -> str:
    """What an interrupted export leaves: the logs it finished, which the same command reuses."""
    if args is None:
        return "the logs exported so far, beside the export directory"
    if args.format == "lerobot":
        return f"nothing half-written; {args.out}/ is as it was"
    return f"the logs exported so far, in {args.out}.partial/ (the previous export is untouched)"


@interruptible(PROG, build_parser, _kept)
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.format == "lerobot":
        from dualres.lerobot.cli_import import export_main

        return export_main(args, PROG)
    try:
        config = ExportConfig(
            variant=VariantName(args.variant),
            val_fraction=args.val_fraction,
            seed=args.seed,
            max_gaze_hold_steps=args.max_gaze_hold,
            gaze_outside=GazeOutside(args.gaze_outside),
            fovea_margin_px=args.fovea_margin,
            sim_state=args.state,
            after_takeover=args.after_takeover,
            max_shard_bytes=args.max_shard_mb << 20,
            reduced_decode=args.reduced_decode,
        )
        topic_map = load_topics(args.topics)
        summary = run_export(
            args.logs,
            args.out,
            config,
            annotations=None if args.annotations is None else str(args.annotations),
            jobs=resolve_jobs(args.jobs),
            engine=args.engine,
            force=args.force,
            topic_map=topic_map,
            progress=show_bar(args.quiet),
            wait=args.wait,
        )
    except (DualresError, OSError) as caught:
        exc = user_error(caught)
        for line in str(exc).splitlines():
            print(f"dualres-export: error: {line}", file=sys.stderr)
        return exc.exit_code
    m = summary.manifest
    manifest_path = summary.out_dir / MANIFEST_NAME
    if args.json:
        print(json.dumps(_json_summary(summary, manifest_path), indent=1))
        if not summary.up_to_date:
            print_wrote(f"{len(m.shards)} shards in {summary.out_dir}/", manifest_path, json=True)
        return EXIT_OK
    rows = m.rows or Rows(0, 0, 0)  # an export on disk always has them
    if summary.up_to_date:
        print(
            f"{summary.out_dir}: up to date ({rows.total} samples, variant "
            f"{m.variant}); pass --force to rebuild"
        )
        return EXIT_OK
    dropped = ", ".join(f"{k} {v}" for k, v in m.dropped.items() if v) or "none"
    steps = sum(e.rows for e in m.episodes)
    rate = steps / summary.seconds if summary.seconds > 0 else 0.0
    reused = f", {summary.reused} resumed" if summary.reused else ""
    val_episodes = len(m.split.val) if m.split else 0
    print(
        f"{summary.out_dir}: {rows.train} train / {rows.val} val samples from "
        f"{len(m.episodes)} episodes ({val_episodes} val{reused}), variant "
        f"{m.variant}, {len(m.shards)} shards; dropped steps: {dropped}; "
        f"{summary.seconds:.1f} s ({rate:.0f} steps/s)"
    )
    print_wrote(f"{len(m.shards)} shards in {summary.out_dir}/", manifest_path)
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
