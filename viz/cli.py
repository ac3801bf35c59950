"""``dualres-viz``: look at logs, their annotations and rollouts in Rerun.

    dualres-viz logs/*.mcap --save episodes.rrd       # headless: one recording per log
    dualres-viz ep.mcap --annotations runs/annot/      # sidecars from another directory
    dualres-viz --summary annotations/ --save summary.rrd
    dualres-viz ep.mcap --serve                         # web viewer on 127.0.0.1 only

Rerun's standard flags (``--save``, ``--serve``, ``--connect``, ``--url``, ``--headless``,
``--stdout``) come from ``rr.script_add_args``. Without one of them a native viewer is spawned.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import rerun as rr
from tqdm import tqdm

from dualres.data.cli.args import (
    add_quiet,
    add_topics,
    command_parser,
    load_topics,
    print_wrote,
    show_bar,
)
from dualres.data.cli.inputs import find_logs
from dualres.data.cli.interrupt import interruptible, kept_in
from dualres.data.errors import EXIT_OK, DualresError, UsageError
from dualres.data.protocol.atomic import user_error

from . import blueprint as bp
from . import sinks
from .episode import log_episode
from .sinks import LOOPBACK, Output, check_display, warn_if_exposed
from .sources import open_source

PROG = "dualres-viz"


DESCRIPTION = """\
Show dualres logs, annotation sidecars and rollouts in Rerun (docs/viz.md).

  dualres-viz logs/*.mcap --save episodes.rrd       # headless: one recording per log
  dualres-viz ep.mcap --annotations runs/annot/      # sidecars from another directory
  dualres-viz bag.mcap --topics my_rig.toml --save bag.rrd   # a ROS 2 bag
  dualres-viz --summary annotations/ --save summary.rrd
  dualres-viz ep.mcap --serve                         # web viewer on localhost

Rerun's standard flags (--save, --serve, --connect, --url, --headless, --stdout) come from
rr.script_add_args. Without one of them a native viewer is spawned."""


def build_parser() -> argparse.ArgumentParser:
    parser = command_parser(
        PROG,
        DESCRIPTION,
        examples=(
            "dualres-viz sample_logs/episode_000003.mcap --save ep.rrd",
            "dualres-viz sample_logs/ --serve",
        ),
    )
    parser.add_argument(
        "logs",
        nargs="*",
        type=Path,
        metavar="LOG|DIR|GLOB",
        help="episode or rollout logs (.mcap), directories (searched for *.mcap) or glob "
        "patterns; a log given twice is shown once",
    )
    parser.add_argument(
        "--annotations",
        type=Path,
        default=None,
        metavar="DIR",
        help="directory holding the <log stem>.annot.mcap sidecars (default: annotations/ "
        "beside each log)",
    )
    parser.add_argument(
        "--summary",
        type=Path,
        default=None,
        metavar="DIR",
        help="show the summary of an annotation run (summary.json + sidecars in DIR) "
        "instead of logs (default: show the logs)",
    )
    parser.add_argument(
        "--network-stride",
        type=int,
        default=10,
        metavar="N",
        help="compute the networks' inputs (foveated crops, peripheral images) on every N-th "
        "step; each costs a JPEG decode per eye; 1: every step, 0: never",
    )
    add_topics(parser)
    add_quiet(parser)
    rr.script_add_args(parser)
    serve = parser.add_argument_group("--serve")
    serve.add_argument(
        "--bind",
        default=LOOPBACK,
        metavar="ADDR",
        help="address the web viewer listens on (default %(default)s: this machine only; the "
        "viewer has no authentication, so another address is for trusted networks)",
    )
    serve.add_argument(
        "--grpc-port", type=int, default=9876, metavar="N", help="gRPC port (default: %(default)s)"
    )
    serve.add_argument(
        "--web-port", type=int, default=9090, metavar="N", help="web port (default: %(default)s)"
    )
    _describe_rerun_args(parser)
    return parser


def _describe_rerun_args(parser: argparse.ArgumentParser) -> None:
    """rr.script_add_args's options in the shared vocabulary: a metavar and a stated default."""
    helps = {
        "headless": "do not spawn a viewer (with --save, --serve or --connect)",
        "connect": "send the recordings to a running viewer (see --url)",
        "serve": "serve the recordings and open the web viewer in a browser",
        "stdout": "write the recordings to stdout, to be piped into a Rerun viewer",
    }
    for action in parser._actions:
        if action.dest in helps:
            action.help = helps[action.dest]
        elif action.dest == "save":
            action.metavar = "FILE"
            action.help = "save the recordings to one .rrd file (default: no file; a viewer)"
        elif action.dest == "url":
            action.metavar = "URL"
            action.help = (
                "with --connect: the Rerun URL to connect to (default: the local viewer, "
                "rerun+http://127.0.0.1:9876/proxy)"
            )


def _check_args(args: argparse.Namespace) -> None:
    if not args.logs and args.summary is None:
        raise UsageError("give one or more logs (dualres-viz ep.mcap) or --summary DIR")
    if args.logs and args.summary is not None:
        raise UsageError("--summary DIR shows an annotation run on its own; drop the logs")
    if args.network_stride < 0:
        raise UsageError(f"--network-stride must be >= 0, got {args.network_stride}")
    if args.serve:
        warn_if_exposed(args.bind)
    if args.save:
        sinks.save_target(args.save)  # refuses a file that is not a recording, before any work
    if args.logs:  # files, directories, globs; each once, in its first spelling
        args.logs, problems = find_logs(args.logs)
        if problems:
            raise UsageError("\n".join(problems))


def _warn(message: str) -> None:
    print(f"dualres-viz: warning: {message}", file=sys.stderr)


def unique_logs(logs: list[Path]) -> list[Path]:
    """The logs in the order given, each once (the same file named twice is shown once)."""
    seen: dict[Path, Path] = {}
    for log in logs:
        seen.setdefault(log.resolve(), log)
    return list(seen.values())


def _show_logs(args: argparse.Namespace) -> int:
    exit_code = EXIT_OK
    topic_map = load_topics(args.topics)
    output = Output(args, bp.episode_blueprint(args.network_stride))
    shown = 0
    try:
        for log_path in unique_logs(args.logs):
            try:
                source = open_source(log_path, args.annotations, topic_map)
            except DualresError as exc:
                print(f"dualres-viz: error: {exc}", file=sys.stderr)
                exit_code = max(exit_code, exc.exit_code)
                continue
            for note in source.notes:
                _warn(note)
            cameras = source.episode.cameras  # a one-camera log gets the left views only
            layout = (
                bp.episode_blueprint(args.network_stride, cameras) if len(cameras) < 2 else None
            )
            rec = output.new_recording(bp.APPLICATION_ID, source.recording_id, layout)
            try:
                with tqdm(
                    total=len(source.episode),
                    desc=log_path.name,
                    unit="step",
                    file=sys.stderr,
                    disable=not show_bar(args.quiet),
                    leave=False,
                ) as bar:
                    log_episode(
                        rec, source, network_stride=args.network_stride, progress=bar.update
                    )
            except DualresError as exc:  # e.g. a damaged image chunk: no recording of it
                output.drop_recording(rec)
                print(f"dualres-viz: error: {exc}", file=sys.stderr)
                exit_code = max(exit_code, exc.exit_code)
                continue
            except BaseException:
                output.close_recording(rec)
                raise
            output.close_recording(rec)
            shown += 1
            if not args.quiet:
                print(f"{PROG}: {log_path}: {len(source.episode)} steps", file=sys.stderr)
        output.finish()
    except BaseException:
        output.abort()
        raise
    _report_save(args, shown)
    return exit_code


def _report_save(args: argparse.Namespace, recordings: int) -> None:
    """The last line: where the recordings went (--save), as every dualres command ends."""
    if args.save and recordings:
        print_wrote(f"{recordings} recording(s) to {args.save}")


def _show_summary(args: argparse.Namespace) -> int:
    from .summary import load_run, log_summary

    run = load_run(args.summary)
    for note in run.notes:
        _warn(note)
    output = Output(args, bp.summary_blueprint(run.rule_names))
    try:
        rec = output.new_recording(bp.SUMMARY_APPLICATION_ID, run.recording_id)
        log_summary(rec, run)
        output.close_recording(rec)
        output.finish()
    except BaseException:
        output.abort()
        raise
    if not args.quiet:
        print(f"{PROG}: {args.summary}: {len(run.episodes)} episodes", file=sys.stderr)
    _report_save(args, 1)
    return EXIT_OK


@interruptible(PROG, build_parser, kept_in("nothing half-written (a --save file is written whole)"))
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_args(args)
        check_display(args)
        if args.summary is not None:
            return _show_summary(args)
        return _show_logs(args)
    except (DualresError, OSError) as caught:
        exc = user_error(caught)
        for line in str(exc).splitlines():
            print(f"dualres-viz: error: {line}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


def run() -> None:
    """The console script: :func:`main`, then exit. When a saved recording could not be written
    (a full disk, :data:`dualres.viz.sinks.WRITER_FAILED`), the error line is already printed
    and Rerun's own shutdown can wait for its dead file writer for ever, so the process ends at
    once (the parts left are removed by the next ``--save``)."""
    code = main()
    if sinks.WRITER_FAILED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
