"""``dualres-validate LOG|DIR|GLOB... [--topics FILE] [--json]``: check logs against the contract.

Prints one line per log that passes and a table per log with problems (``--tables``: a
table for every log). Exit 0 when every log passes, 1 when some log has problems, 2 when an
input cannot be read at all or the arguments are wrong (docs/cli.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from dualres.data.cli.args import (
    add_json,
    add_quiet,
    add_topics,
    command_parser,
    load_topics,
    show_bar,
)
from dualres.data.cli.inputs import find_logs, printable
from dualres.data.cli.interrupt import interruptible
from dualres.data.errors import EXIT_OK, DualresError, UsageError
from dualres.data.io.topic_map import TopicMap
from dualres.data.validate._report import WARN
from dualres.data.validate.exports import is_export, validate_export
from dualres.data.validate.logs import FAIL, LogReport, validate_path

PROG = "dualres-validate"


def expand_inputs(inputs: Sequence[str]) -> tuple[list[Path], list[LogReport]]:
    """Files (and export directories) to validate, and a report for each input that names
    nothing readable (the wording of :func:`dualres.data.cli.inputs.find_logs`)."""
    files: list[Path] = []
    missing: list[LogReport] = []
    for arg in inputs:
        if is_export(Path(arg)):
            files.append(Path(arg))
            continue
        found, problems = find_logs([arg], utf8_names=False)
        for problem in problems:
            report = LogReport(arg, readable=False)
            report.add("readable", FAIL, "not found", [problem])
            missing.append(report)
        files.extend(found)
    return list(dict.fromkeys(files)), missing  # keep order, drop duplicates


def _not_found(report: LogReport) -> bool:
    """A report :func:`expand_inputs` made for an argument that names no file."""
    return not report.readable and report.checks[0].detail == "not found"


def format_line(report: LogReport) -> str:
    """One line for a log or export that passes (warnings counted): the table is for inputs to
    look at; a note (what a one-camera log cannot do) follows on a line of its own."""
    line = f"{report.path}  {report.status.upper()}  ({_about(report)})"
    warned = [f"{c.name} ({c.detail})" for c in report.checks if c.status == WARN]
    if warned:
        line += f"  warnings: {'; '.join(warned)} (--tables for details)"
    return "\n".join([line, *(f"  note: {note}" for note in report.notes)])


def _about(report: LogReport, *, topics: bool = True) -> str:
    """What a report is of: a log's contract, steps, duration (and topics); an export's
    variant, rows and shards (its checks' details)."""
    if report.kind == "export":
        details = [c.detail for c in report.checks if c.name in ("manifest", "shards")]
        return "; ".join(details)
    about = (
        f"contract {report.contract_version or '?'}, {report.steps} steps, "
        f"{report.duration_s:.1f} s"
    )
    return f"{about}, {len(report.topics)} topics" if topics else about


def format_report(report: LogReport) -> str:
    head = f"{report.path}  {report.status.upper()}"
    if report.readable and report.kind == "log":  # an export's checks say what it holds
        head += f"  ({_about(report, topics=False)})"
    lines = [head]
    width = max([len(c.name) for c in report.checks] + [5])
    for c in report.checks:
        lines.append(f"  {c.name:<{width}}  {c.status:<4}  {c.detail}")
    if report.topics:
        tw = max(len(t.topic) for t in report.topics)
        sw = max(len(t.schema) for t in report.topics)
        lines.append(f"  {'topic':<{tw}}  {'schema':<{sw}}  {'messages':>8}  {'rate_hz':>7}")
        for t in report.topics:
            rate = "-" if math.isnan(t.rate_hz) else f"{t.rate_hz:.1f}"
            lines.append(f"  {t.topic:<{tw}}  {t.schema:<{sw}}  {t.messages:>8}  {rate:>7}")
    for line in report.problems:
        lines.append(f"  problem: {line}")
    for line in report.warnings:
        lines.append(f"  warning: {line}")
    for line in report.notes:
        lines.append(f"  note: {line}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        PROG,
        "Check teleoperation logs (MCAP) against the dualres log contract "
        "(docs/log-contract.md): one line per log that passes, a table per log with problems "
        "(--tables: for every log), then a summary line.",
        epilog="exit status: 0 every log passes, 1 some log has problems, 2 an input cannot be "
        "read or the arguments are wrong (docs/cli.md)",
        examples=(
            "dualres-validate sample_logs/",
            "dualres-validate 'bags/*.mcap' --topics docs/topics-zed-ros2.toml --json",
        ),
    )
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="LOG|DIR|GLOB",
        help="log files, directories (searched for *.mcap; an export directory's shards are "
        "checked against its manifest) or glob patterns",
    )
    add_topics(p)
    add_json(p, "the reports")
    p.add_argument(
        "--strict",
        action="store_true",
        help="treat warnings (dropped or unpaired frames, gaps, blinks) as problems",
    )
    p.add_argument(
        "--sample-frames",
        type=int,
        default=3,
        metavar="N",
        help="frames per camera decoded to check the images; 0: none",
    )
    p.add_argument(
        "--no-crc",
        action="store_true",
        help="skip the CRC check of every chunk (faster on thousands of files)",
    )
    p.add_argument(
        "--tables",
        action="store_true",
        help="print the whole table (checks, topics) for every log; without it a log that "
        "passes gets one line and only a log with problems gets its table",
    )
    add_quiet(p)
    return p


def _kept(args: argparse.Namespace | None) -> str:
    return "nothing to keep (dualres-validate writes no file; the logs are untouched)"


@interruptible(PROG, build_parser, _kept)
def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.sample_frames < 0:
            raise UsageError(f"--sample-frames must be >= 0, got {args.sample_frames}")
        topic_map = load_topics(args.topics)
    except DualresError as exc:
        print(printable(f"{PROG}: error: {exc}"), file=sys.stderr)
        return exc.exit_code
    files, missing = expand_inputs(args.inputs)
    reports = missing + _validate_files(files, topic_map, args)
    if not args.json:
        for report in reports:
            if _not_found(report):
                tqdm.write(printable(format_report(report)) + "\n", file=sys.stdout)
    summary = _summary(reports, args.strict)
    if args.json:
        print(json.dumps({"logs": [r.to_dict() for r in reports], **summary}, indent=1))
    else:
        print(_summary_line(reports, summary))
    return summary["exit_code"]


def _validate_files(
    files: list[Path], topic_map: TopicMap | None, args: argparse.Namespace
) -> list[LogReport]:
    """A report per file (an export directory is checked against its manifest); without
    ``--json`` each table is printed as soon as its file is done."""
    bar = tqdm(
        files,
        desc="validating",
        unit="log",
        file=sys.stderr,
        disable=len(files) < 2 or not show_bar(args.quiet),
        leave=False,
    )
    reports: list[LogReport] = []
    for path in bar:
        if is_export(path):
            report = validate_export(path)
        else:
            report = validate_path(
                path, topic_map, sample_frames=args.sample_frames, verify_chunks=not args.no_crc
            )
        reports.append(report)
        if not args.json:
            tqdm.write(printable(_printed(report, args)), file=sys.stdout)
    return reports


def _printed(report: LogReport, args: argparse.Namespace) -> str:
    """A passing log's line, or the whole table (a log with problems, or --tables)."""
    if report.readable and report.exit_code(args.strict) == 0 and not args.tables:
        return format_line(report)
    return format_report(report) + "\n"


def _summary(reports: list[LogReport], strict: bool) -> dict[str, int]:
    """How many reports passed, have problems, are unreadable or name no file; the exit status."""
    codes = [r.exit_code(strict) for r in reports]
    passed = codes.count(0)
    not_found = sum(_not_found(r) for r in reports)
    unreadable = sum(not r.readable for r in reports) - not_found
    return {
        "passed": passed,
        "with_problems": len(reports) - passed - unreadable - not_found,
        "unreadable": unreadable,
        "not_found": not_found,
        "exit_code": max(codes, default=EXIT_OK),
    }


def _summary_line(reports: list[LogReport], summary: dict[str, int]) -> str:
    counts = [
        f"{summary['passed']} passed",
        f"{summary['with_problems']} with problems",
        f"{summary['unreadable']} unreadable",
    ]
    if summary["not_found"]:
        counts.append(f"{summary['not_found']} not found")
    exports = sum(r.kind == "export" for r in reports)
    inputs = [f"{len(reports) - exports} log(s)"] if exports < len(reports) or not exports else []
    inputs += [f"{exports} export(s)"] if exports else []
    return f"{' and '.join(inputs)}: {', '.join(counts)}"


if __name__ == "__main__":
    sys.exit(main())
