"""``dualres-eval RUN --trials N``: run Algorithm 1 in the simulator on held-out seeds."""

from __future__ import annotations

import argparse
import contextlib
import shutil
import sys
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
from dualres.data.shards import columns as S

from .eval_plan import (
    PLAN_NAME,
    REPORT_NAME,
    ROLLOUTS_DIR,
    TAKEOVER_AT,
    TRIALS_DIR,
    EvalPlan,
    TakeoverAt,
    check_out,
    save_plan,
    save_trial,
    time_left,
)
from .run_config import load_run_config
from .sim_view import FrameSource, GazeSource

if TYPE_CHECKING:
    from dualres.policy import Policy

    from .evaluate import TrialResult
    from .records import TrialRecord

# torch (the policy, the evaluator) is imported when the evaluation starts, so that --help and a
# wrong argument answer at once

PROG = "dualres-eval"
DEFAULT_SEED_OFFSET = 100_000


def build_parser() -> argparse.ArgumentParser:
    p = command_parser(
        PROG,
        "Run Algorithm 1 with a trained run's networks in the simulator on held-out seeds; write "
        "one rollout log per trial and report.json (docs/train.md).",
        examples=(
            "dualres-eval models/proposed --trials 20",
            "dualres-eval my_runs/proposed --trials 16 -o my_runs/proposed/eval16",
        ),
    )
    p.add_argument("run", type=Path, metavar="RUN", help="run directory written by dualres-train")
    p.add_argument(
        "--trials",
        type=int,
        default=16,
        metavar="N",
        help="number of trials (default: %(default)s, as in the paper)",
    )
    p.add_argument(
        "--seed-offset",
        type=int,
        default=DEFAULT_SEED_OFFSET,
        metavar="N",
        help="first simulator seed; seeds of training episodes are skipped",
    )
    p.add_argument(
        "--seeds",
        default=None,
        metavar="N,N,...",
        help="evaluate exactly these simulator seeds, e.g. to replay trials of a report; a "
        "training episode's seed is refused (default: --trials seeds from --seed-offset)",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=500,
        metavar="N",
        help="step limit per trial (default: %(default)s, as in the paper)",
    )
    add_out(p, "output directory (default: RUN/eval)", old=("--output",))
    p.add_argument(
        "--frame-size",
        default=None,
        metavar="WxH",
        help="simulator frame size (default: the training logs', else 1280x720)",
    )
    p.add_argument(
        "--gaze",
        choices=[g.value for g in GazeSource],
        default=GazeSource.PREDICTED.value,
        help="where the fovea is cut: at the gaze predictor's output (Algorithm 1), or at the "
        "operator's fixation target (the oracle-gaze rung of docs/results.md)",
    )
    p.add_argument(
        "--frames",
        choices=[f.value for f in FrameSource],
        default=FrameSource.JPEG.value,
        help="what the networks see: each rendered frame as dualres-sim record stores it (JPEG "
        "at the simulator's quality, decoded: the training shards' domain; the default), or the "
        "renders themselves (every evaluation before the default changed)",
    )
    p.add_argument(
        "--gaze-refinement",
        type=int,
        default=None,
        metavar="N",
        help="refine the predicted gaze N times per step with the run's gaze_refine network, "
        "0 for none (default: the run's gaze_refinement_steps; docs/train.md)",
    )
    p.add_argument(
        "--recovery-threshold",
        type=float,
        default=None,
        metavar="X",
        help="the recovery classifier's P(failure) above which a recovery starts, 0 to 1 (a departure "
        "when not 0.5, Algorithm 1's; docs/train.md) (default: the run's recovery_threshold)",
    )
    _add_takeover(p)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted evaluation in -o: keep its finished trials, run the rest "
        "(the options must be the evaluation's)",
    )
    add_force(mode, "overwrite an existing evaluation")
    p.add_argument("--wait", action="store_true", help="wait for another run writing -o to finish")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="torch CPU threads; 1 leaves the other cores to the renderer (batch-1 inference)",
    )
    add_json(p, "the report (report.json)")
    add_quiet(p)
    return p


def _add_takeover(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--takeover",
        nargs="?",
        const="miss",
        choices=TAKEOVER_AT,
        help="DAgger: the policy drives, then the scripted operator takes over: after the "
        "policy's first miss (miss, the default), backing off and threading; or in front of the "
        "eye before the policy's attempt (approach), aiming its own; or where the policy's "
        "recovery starts in front of the eye without a miss (false_start); or closer than "
        "its pre-insert point (close_in), pushing in from there; the rollouts are "
        "demonstration logs for dualres-annotate and dualres-export, labelled from the "
        'simulator (docs/train.md, "DAgger")',
    )


def frame_size(arg: str | None, trained: list[int] | None) -> tuple[int, int]:
    """(width, height) of the simulator frames: --frame-size, else the training logs' size."""
    if arg is None:
        return (int(trained[0]), int(trained[1])) if trained else S.FULL_SIZE
    try:
        w, h = (int(v) for v in arg.lower().split("x"))
    except ValueError:
        raise UsageError(f"--frame-size must look like 1280x720, got {arg!r}") from None
    return w, h


def _run_trials(
    policy: Policy,
    plan: EvalPlan,
    out: Path,
    args: argparse.Namespace,
    kept: dict[int, TrialRecord],
) -> list[TrialResult]:
    """One trial per seed in one simulator, but those ``kept`` (finished by the evaluation being
    resumed); each finished trial's result saved beside its rollout; a line per trial on
    stderr unless --quiet, with the time left."""
    from dualres.sim.env import NeedleThreadingEnv, SimConfig

    from .evaluate import TrialResult, physics_resets, run_trial

    results, seconds = [], []
    width, height = plan.frame_size
    # a takeover episode records in a simulator of its own (dualres.sim.record)
    config = SimConfig(width=width, height=height, max_steps=args.max_steps)
    env = None if plan.takeover else NeedleThreadingEnv(config)
    n = len(plan.seeds)
    try:
        for i, seed in enumerate(plan.seeds):
            if i in kept:
                results.append(TrialResult(**kept[i]))
                continue
            path = out / ROLLOUTS_DIR / f"trial_{i:03d}_seed{seed}.mcap"
            if env is None:
                from .takeover import record_takeover

                at = TakeoverAt(plan.takeover_at)
                r = record_takeover(policy, seed, path, args.max_steps, (width, height), at)
            else:
                r = run_trial(
                    policy,
                    seed,
                    path,
                    args.max_steps,
                    env,
                    gaze=GazeSource(args.gaze),
                    frames=FrameSource(args.frames),
                )
            save_trial(out, i, r.record())
            results.append(r)
            seconds.append(r.total_seconds)
            if args.quiet:
                continue
            left = sum(1 for j in range(i + 1, n) if j not in kept)
            print(
                f"[trial {i + 1}/{n}] seed {seed}: {r.steps} steps, pick "
                f"{'yes' if r.pick_success else 'no'}, thread "
                f"{'yes' if r.thread_success else 'no'}, recoveries "
                f"{r.recoveries_started}"
                + (
                    ", ended by a physics reset (MuJoCo reset the diverged scene)"
                    if physics_resets([r])
                    else ""
                )
                + f", {r.steps / r.control_seconds:.1f} steps/s; "
                f"{time_left(seconds, left)}",
                file=sys.stderr,
                flush=True,
            )
    finally:
        if env is not None:
            env.close()
    return results


@interruptible(
    PROG,
    build_parser,
    kept_in("the rollouts of the trials finished so far, in {out}/", lambda a: a.run / "eval"),
)
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with contextlib.ExitStack() as held:  # the output's lock, for the whole evaluation
        return _main(args, held)


def _seeds(args: argparse.Namespace, training_seeds: list[int]) -> list[int]:
    """--seeds as given (none of them a training seed), else --trials held-out seeds."""
    from .evaluate import held_out_seeds

    if args.seeds is None:
        return held_out_seeds(args.trials, args.seed_offset, training_seeds)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise UsageError(
            f"--seeds must be integers separated by commas, got {args.seeds!r}"
        ) from None
    if not seeds:
        raise UsageError("--seeds names no seed")
    trained = sorted(set(seeds) & set(training_seeds))
    if trained:
        raise UsageError(
            f"--seeds {','.join(map(str, trained))}: training episode seed(s) of this run; "
            "evaluate on held-out seeds"
        )
    return list(dict.fromkeys(seeds))


def _check_args(args: argparse.Namespace, run: Path) -> None:
    if args.trials < 1:
        raise UsageError(f"--trials must be >= 1, got {args.trials}")
    if args.recovery_threshold is not None and not 0.0 <= args.recovery_threshold <= 1.0:
        raise UsageError(
            f"--recovery-threshold is a probability, 0 to 1, got {args.recovery_threshold}"
        )
    if args.gaze_refinement is not None and args.gaze_refinement < 0:
        raise UsageError(f"--gaze-refinement must be >= 0, got {args.gaze_refinement}")
    takeover = args.takeover is not None
    if takeover and (args.gaze != GazeSource.PREDICTED or args.frames != FrameSource.JPEG):
        raise UsageError(
            "--takeover records what the policy sees in a robot loop: leave --gaze and --frames "
            "at their defaults"
        )
    if args.max_steps < 1:
        raise UsageError(f"--max-steps must be >= 1, got {args.max_steps}")
    if not run.exists():
        raise UsageError(
            f"{run}: does not exist; name a run directory written by dualres-train "
            "(the committed run: models/proposed)"
        )


def _prepare_out(out: Path, plan: EvalPlan, *, force: bool) -> None:
    """``--force``: the earlier evaluation's files go; then the folders, the plan, and no
    temporary file a killed run left."""
    if force and out.exists():
        for name in (ROLLOUTS_DIR, TRIALS_DIR):
            shutil.rmtree(out / name, ignore_errors=True)
        for name in (PLAN_NAME, REPORT_NAME, "success.png"):
            (out / name).unlink(missing_ok=True)
    for folder in (out, out / ROLLOUTS_DIR, out / TRIALS_DIR):
        folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(folder)  # what a killed run was writing
    save_plan(out, plan)


def _main(args: argparse.Namespace, held: contextlib.ExitStack) -> int:
    run = recorded(args.run)  # paths as the report records them
    out = recorded(args.out or args.run / "eval")
    try:
        _check_args(args, run)
        from dualres.policy import Policy

        from .evaluate import summarise

        policy = Policy.from_run(
            run,
            gaze_refinement_steps=args.gaze_refinement,
            recovery_threshold=args.recovery_threshold,
        )
        if args.threads:
            import torch

            torch.set_num_threads(args.threads)
        saved = load_run_config(run)
        training_seeds = [int(s) for s in saved.training_seeds]
        plan = EvalPlan(
            run=str(run),
            seeds=_seeds(args, training_seeds),
            max_steps=args.max_steps,
            gaze=args.gaze,
            frames=args.frames,
            frame_size=list(frame_size(args.frame_size, saved.frame_size)),
            gaze_refinement_steps=policy.gaze_refinement_steps,
            recovery_threshold=policy.decisions.recovery_threshold,
            takeover=args.takeover is not None,
            takeover_at=args.takeover or "miss",
        )
        held.enter_context(OutputLock(out, wait=args.wait))
        kept = check_out(out, plan, resume=args.resume, force=args.force)
        _prepare_out(out, plan, force=args.force)
        if not args.quiet:
            print(plan.estimate_line(PROG), file=sys.stderr)
            if kept:
                print(
                    f"{PROG}: continuing: {len(kept)} of {len(plan.seeds)} trials kept",
                    file=sys.stderr,
                )
        results = _run_trials(policy, plan, out, args, kept)
        report = summarise(policy, results, args.max_steps, run, bool(training_seeds))
        report["gaze"] = args.gaze
        report["frames"] = args.frames
        report["gaze_refinement_steps"] = policy.gaze_refinement_steps
        report["recovery_threshold"] = policy.decisions.recovery_threshold
        from ._setup import write_json
        from .plots import evaluation_png, report_label

        evaluation_png([(report_label(report), report)], out / "success.png")
        write_json(out / "report.json", report)  # last: the report says the evaluation is done
    except (DualresError, OSError) as caught:
        err = user_error(caught)
        for line in str(err).splitlines():
            print(f"dualres-eval: error: {line}", file=sys.stderr)
        return err.exit_code
    if not report["training_seeds_known"]:
        print(
            f"{PROG}: note: the training seeds are unknown (the export recorded none); seeds start "
            f"at {args.seed_offset}",
            file=sys.stderr,
        )
    from .tables import evaluation_table

    if args.json:
        print((out / "report.json").read_text().rstrip())
    else:
        print(evaluation_table(report))
    print_wrote(
        out / "report.json",
        out / "success.png",
        f"{len(results)} rollout logs in {out}/rollouts/",
        json=args.json,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
