"""Run one experiment into a folder, resumably, and print its report beside the committed run's.

    python experiments/run.py experiments/no_gaze_128x72.toml -o work/exp/no_gaze_128x72

Stages, each skipped when its output is there (rerun the same command after an interruption):
  0. an experiment with ``[dagger]`` records its own data first: demonstrations, the committed
     run's takeovers (``dualres-eval --takeover``), annotated and exported together; its train
     stage retrains ``[train] retrain`` with ``--base models/proposed``;
  1. shards: the committed run's (``make reproduce``'s WORK/shards), or for an experiment whose
     labels or images differ, its own export of the committed run's 480 logs (WORK/logs; the
     first ``[shards] episodes`` of them for a capped row) into OUT/shards, from its own
     annotation (OUT/annotations) where its labels differ;
  2. train: ``dualres-train SHARDS -o OUT/run --preset P --ablation A --set ... --base BASE
     --networks RETRAIN``: the networks ``[train] retrain`` names train (a network cut off
     continues from its last finished epoch: --resume), the others are the base run's (the
     committed run, or make reproduce's rebuild of it on WORK/shards); with nothing to retrain,
     ``--reuse BASE`` checks that every network is identical to one of the base run;
  3. evaluate: ``dualres-eval RUN --trials N --seed-offset S --max-steps M --gaze G -o OUT/eval``
     (a cut-off evaluation starts again, or continues where dualres-eval --resume can).
``--dry-run`` prints the commands. Nothing is written under models/. ``--delete-shards`` deletes
an experiment's own OUT/shards once its training is done (an image row's take gigabytes);
a rerun that has to train again exports them again.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from experiment import (  # noqa: E402
    COMMITTED_RUN,
    COMMITTED_WORK,
    ROOT,
    Experiment,
    ExperimentError,
    load,
)


def _tool(name: str) -> str:
    """A dualres command from this interpreter's environment (the .venv), else from PATH."""
    beside = Path(sys.executable).parent / name
    return str(beside) if beside.exists() else name


def _committed_run() -> Path:
    """models/proposed as the commands should name it: relative to the working directory."""
    return Path(_relative(COMMITTED_RUN))


def _relative(run: str | Path) -> str:
    """A run of the repository (``models/...``) as the commands name it: relative to the
    working directory."""
    return os.path.relpath(ROOT / run)


def refuse_models(out: Path) -> None:
    """An experiment never writes under models/ (the committed runs)."""
    models = (ROOT / "models").resolve()
    target = out.resolve()
    if target == models or models in target.parents:
        raise ExperimentError(
            f"-o {out}: under models/, where the committed runs live; name a folder of your own, "
            "e.g. -o work/exp/NAME"
        )


Stage = tuple[str, Path, list[str]]  # (stage, the output that marks it done, command)


def dagger_stages(exp: Experiment, out: Path) -> list[Stage]:
    """DAgger's data (``[dagger]``): demonstrations recorded again, the committed run's
    takeovers, both annotated and exported together into OUT/shards."""
    d = exp.dagger
    assert d is not None
    record = ["dualres-sim", "record", "-o", str(out / "demos"), "--episodes", str(d.demos)]
    record += ["--seed", "0", "--dart", "0.5", "--jobs", "2", "--resume"]
    takeover = ["dualres-eval", _relative(d.base), "--takeover", d.takeover_at]
    takeover += ["--trials", str(d.takeovers)]
    takeover += ["--seed-offset", str(d.takeover_seed_offset)]
    takeover += ["--max-steps", str(d.takeover_max_steps), "-o", str(out / "takeover")]
    takeover.append("--resume" if (out / "takeover" / "plan.json").is_file() else "--force")
    logs = [str(out / "demos"), str(out / "takeover" / "rollouts")]
    annotations = str(out / "annotations")
    return [
        ("record demonstrations", out / ".recorded", record),
        ("take over", out / "takeover" / "report.json", takeover),
        (
            "annotate",
            out / ".annotated",
            ["dualres-annotate", *logs, *exp.shards.annotate, "-o", annotations],
        ),
        (
            "export",
            out / ".exported",
            ["dualres-export", *logs, "--annotations", annotations, "-o", str(out / "shards")]
            + [*exp.shards.export_options(), "-j", "2"]
            + (["--after-takeover"] if d.after_takeover else []),
        ),
    ]


def stages(exp: Experiment, out: Path, work: Path, base: Path) -> list[Stage]:
    """(stage, the output that marks it done, command) for each stage, in order."""
    steps: list[Stage] = []
    shards = work / "shards"
    if exp.dagger is not None:
        steps += dagger_stages(exp, out)
        shards = out / "shards"
    elif not exp.shards.committed:
        # the committed annotations serve unless the labels change (a threshold row)
        annotations = out / "annotations" if exp.shards.annotate else work / "annotations"
        shards = out / "shards"
        logs = exp.shards.logs(work / "logs")
        if exp.shards.annotate:
            steps.append(
                (
                    "annotate",
                    out / ".annotated",
                    ["dualres-annotate", *logs, *exp.shards.annotate, "-o", str(annotations)],
                )
            )
        steps.append(
            (
                "export",
                out / ".exported",
                ["dualres-export", *logs, "--annotations", str(annotations)]
                + ["-o", str(shards), *exp.shards.export_options(), "-j", "2"],
            )
        )
    run = _committed_run() if exp.train is None else out / "run"
    if exp.train is not None:
        t = exp.train
        train = ["dualres-train", str(shards), "-o", str(run), "--preset", t.preset]
        train += ["--ablation", t.ablation]
        for item in t.set:
            train += ["--set", item]
        if exp.dagger is not None:  # the other networks: the base run's, as they are
            train += ["--base", _relative(exp.dagger.base), "--networks", ",".join(t.retrain)]
            train += ["--fine-tune"] if exp.dagger.fine_tune else []
        elif t.retrain:
            # the networks [train] retrain leaves out (the experiment changes neither their rows
            # nor their inputs) are the base run's, as they are
            train += ["--base", str(base), "--networks", ",".join(t.retrain)]
        else:  # nothing trains: every network must be identical to one of the base run
            train += ["--reuse", str(base)]
        if (run / "config.json").is_file():
            train.append("--resume")
        steps.append(("train", out / ".trained", train))
    e = exp.evaluation
    evaluate = ["dualres-eval", str(run), "--trials", str(e.trials)]
    evaluate += ["--seed-offset", str(e.seed_offset), "--max-steps", str(e.max_steps)]
    # an evaluation cut off starts again; one whose dualres-eval keeps finished trials (it writes
    # plan.json) continues with them
    again = "--resume" if (out / "eval" / "plan.json").is_file() else "--force"
    evaluate += ["--gaze", e.gaze, "-o", str(out / "eval"), again]
    steps.append(("evaluate", out / "eval" / "report.json", evaluate))
    return steps


def _line(label: str, report: dict[str, Any]) -> str:
    def one(key: str) -> str:
        lo, hi = report[key]["ci95"]
        return f"{report[key]['successes']}/{report['trials']} ({100 * lo:.0f}-{100 * hi:.0f} %)"

    steps = f"{report['max_steps']} steps, seeds from {report['seeds'][0]}, gaze {report['gaze']}"
    return f"  {label:<22} pick {one('pick')}, thread {one('thread')}  [{steps}]"


def summary(exp: Experiment, new: dict[str, Any] | None) -> str:
    """The experiment's report beside the committed run's (and its own committed one)."""
    committed = json.loads((ROOT / COMMITTED_RUN / "eval" / "report.json").read_text())
    lines = [f"{exp.name}: {exp.asks}", _line("committed run", committed)]
    own = exp.load_report()
    if own is not None:
        lines.append(_line("committed report", own))
    if new is not None:
        lines.append(_line("this run", new))
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="experiments/run.py",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example: python experiments/run.py experiments/no_gaze_128x72.toml "
        "-o work/exp/no_gaze_128x72",
    )
    p.add_argument("experiment", type=Path, help="an experiment file, experiments/NAME.toml")
    p.add_argument("-o", "--out", type=Path, required=True, help="folder to write (not models/)")
    p.add_argument(
        "--work",
        type=Path,
        default=COMMITTED_WORK,
        help="make reproduce's folder: logs/, shards/ and run/ of the committed run "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--base",
        type=Path,
        default=None,
        help="the run the networks an experiment does not retrain come from (default: "
        "WORK/run, the committed run rebuilt on WORK/shards; models/proposed serves too)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument(
        "--delete-shards",
        action="store_true",
        help="delete the experiment's own OUT/shards once its training is done (never WORK's)",
    )
    return p


def check_inputs(exp: Experiment, work: Path, base: Path) -> None:
    """What the stages read must exist: make reproduce's logs or shards, and the base run."""
    if exp.dagger is not None:
        return  # it records its own data from the committed run
    if exp.shards.committed:
        needs = [work / "shards"]
    else:  # a threshold row annotates the logs itself; the others export the committed labels
        needs = [Path(p) for p in exp.shards.logs(work / "logs")]
        needs += [] if exp.shards.annotate else [work / "annotations"]
    if exp.train is not None:
        needs.append(base)
    missing = [str(n) for n in needs if not n.exists()]
    if not (work / "logs").is_dir():  # one name for the folder, not each of its logs
        missing = [str(work / "logs")] + [m for m in missing if not m.endswith(".mcap")]
    if missing:
        raise ExperimentError(
            f"{exp.path}: needs {', '.join(missing)}; run `make reproduce` first (it records "
            "the 480 logs, exports the shards and rebuilds the committed run there), or "
            "give --work/--base"
        )


def _own_shards(exp: Experiment, out: Path) -> Path | None:
    """OUT/shards where the experiment exports its own (None: it trains on WORK/shards)."""
    return out / "shards" if exp.dagger is not None or not exp.shards.committed else None


def execute(
    exp: Experiment, out: Path, work: Path, base: Path, delete_shards: bool = False
) -> dict[str, Any]:
    """Run the stages not yet done; the new report. With ``delete_shards``, the experiment's own
    shards go once its training is done."""
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(exp.path, out / "experiment.toml")  # the recipe beside its outputs
    shards = _own_shards(exp, out)
    deleted = out / ".shards_deleted"  # --delete-shards deleted them after a training
    if shards is not None and deleted.exists() and not (out / ".trained").exists():
        (out / ".exported").unlink(missing_ok=True)  # a training that must run again: re-export
        deleted.unlink()
    for name, done, command in stages(exp, out, work, base):
        if done.exists():
            print(f"{exp.name}: {name}: done ({done})")
        else:
            print(f"{exp.name}: {name}: {shlex.join(command)}", flush=True)
            subprocess.run([_tool(command[0]), *command[1:]], check=True)
            if done.name.startswith("."):
                done.touch()
        if name == "train" and delete_shards and shards is not None and shards.exists():
            shutil.rmtree(shards)
            deleted.touch()
            print(f"{exp.name}: deleted {shards} (--delete-shards; its training is done)")
    report: dict[str, Any] = json.loads((out / "eval" / "report.json").read_text())
    return report


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        exp = load(args.experiment)
        refuse_models(args.out)
        base = args.base or args.work / "run"
        if args.dry_run:
            for name, _, command in stages(exp, args.out, args.work, base):
                print(f"# {name}\n{shlex.join(command)}")
            return 0
        check_inputs(exp, args.work, base)
        print(summary(exp, execute(exp, args.out, args.work, base, args.delete_shards)))
        return 0
    except ExperimentError as e:
        print(f"experiments/run.py: {e}", file=sys.stderr)
        return 2
    except subprocess.CalledProcessError as e:
        print(
            f"experiments/run.py: {shlex.join(e.cmd)} failed (exit {e.returncode}); "
            "fix it and run the same command again: finished stages are kept",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
