"""Plain-text tables of a training run's metrics and an evaluation's report (paper formats)."""

from __future__ import annotations

import math
from typing import Literal

from .records import EvalReport, NetworkMetrics, TrainMetrics, WindowReport

EYES_AXES = ("left_horizontal", "left_vertical", "right_horizontal", "right_vertical")


def _f(v: object, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def training_table(metrics: TrainMetrics) -> str:
    nets = metrics["networks"]
    lines = [
        f"ablation {metrics['ablation']}: {metrics['samples']['train']} train / "
        f"{metrics['samples']['val']} val samples, {metrics['wall_clock_s']:.1f} s wall clock",
        "",
        f"{'network':<20} {'train rows':>10} {'val rows':>8} {'best epoch':>10} {'val loss':>9}",
    ]
    for name, m in nets.items():
        lines.append(
            f"{name:<20} {m['samples_train']:>10} {m['samples_val']:>8} "
            f"{m['best_epoch']:>10} {_f(m['val_loss'], 4):>9}"
        )
    if "gaze" in nets:  # Table III
        lines += ["", "gaze median error (% of width / height)  Left H   Left V   Right H  Right V"]
        split: Literal["train", "val"]
        for split in ("train", "val"):
            vals = nets["gaze"].get(split, {})
            row = " ".join(f"{_f(vals.get(f'gaze_median_error_pct_{k}')):>8}" for k in EYES_AXES)
            lines.append(f"{split + ' set':<41}{row}")
    classifiers = [n for n in ("recovery_classifier", "speed_classifier", "gripper") if n in nets]
    if classifiers:  # Table V
        lines += ["", f"{'classifier accuracy (%)':<24} {'train':>8} {'val':>8}"]
        for name in classifiers:
            tr = nets[name].get("train", {}).get("accuracy_pct")
            va = nets[name].get("val", {}).get("accuracy_pct")
            lines.append(f"{name:<24} {_f(tr, 2):>8} {_f(va, 2):>8}")
    recovery = nets.get("recovery_classifier")
    windows = recovery.get("failure_windows") if recovery is not None else None
    if windows and windows["windows"]:
        lines += ["", _windows_line(nets["recovery_classifier"])]
    macs = metrics["macs"]
    lines += [
        "",
        f"MACs per control step: {macs['pipeline_gmacs']:.3f} G (all networks once) vs "
        f"{macs['no_gaze_1280x720_gmacs']:.2f} G without gaze at 1280x720: "
        f"{macs['ratio']:.1f}x fewer (paper: 7.21 vs 58.3 G, 8.1x)",
    ]
    return "\n".join(lines)


def _windows_line(m: NetworkMetrics) -> str:
    """The recovery classifier at the validation failure windows (dualres.train.failure_windows)."""

    def part(r: WindowReport) -> str:
        found = round(r["detected_pct"] * r["windows"] / 100)
        return (
            f"P(failure) > {r['threshold']:g} detects {found} of {r['windows']} failure windows, "
            f"false starts in {r['false_start_episodes_pct']:.0f} % of {r['episodes']} episodes"
        )

    line = f"recovery_classifier on validation: {part(m['failure_windows'])}"
    at_half = m.get("failure_windows_at_0.5")
    if at_half and m["failure_windows"]["threshold"] != 0.5:
        line += f" (at 0.5: {round(at_half['detected_pct'] * at_half['windows'] / 100)})"
    return line


def evaluation_table(report: EvalReport) -> str:
    p, t = report["pick"], report["thread"]
    lines = [
        f"{report['trials']} trials (seeds {seed_list(report['seeds'])}), "
        f"ablation {report['ablation']}, max {report['max_steps']} steps",
        "",
        f"{'':<8} {'success':>8} {'rate %':>7} {'95% CI (Wilson)':>18}",
        f"{'pick':<8} {p['successes']:>8} {100 * p['rate']:>7.2f} "
        f"{100 * p['ci95'][0]:>8.1f}-{100 * p['ci95'][1]:<8.1f}",
        f"{'thread':<8} {t['successes']:>8} {100 * t['rate']:>7.2f} "
        f"{100 * t['ci95'][0]:>8.1f}-{100 * t['ci95'][1]:<8.1f}",
        "",
        "steps per branch: " + ", ".join(f"{k} {v}" for k, v in report["steps_per_branch"].items()),
        f"recoveries started {report['recoveries']['started']}, ended in success "
        f"{report['recoveries']['ended_in_success']} (paper: 12 of 13)"
        + (
            f"; P(failure) threshold {report['recovery_threshold']:g}"
            if "recovery_threshold" in report
            else ""
        ),
        *_after_miss_line(report),
        *(
            [
                f"physics: MuJoCo reset a diverged scene in {len(report['physics_resets'])} "
                f"trial(s) (seeds {seed_list(report['physics_resets'])}); each ended there, "
                "not threaded"
            ]
            if report.get("physics_resets")
            else []
        ),
        f"control steps/s {report['control_steps_per_s']:.2f} (rendering + all networks; "
        "paper: 10 Hz)",
    ]
    return "\n".join(lines)


def seed_list(seeds: list[int]) -> str:
    """``100000..100019`` for consecutive seeds, else ``100009, 100000``."""
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds))


def _after_miss_line(report: EvalReport) -> list[str]:
    if "after_miss" not in report:
        return []
    a = report["after_miss"]
    return [
        f"after a miss: a recovery followed {a['followed_by_recovery']} of {a['misses']} misses; "
        f"{a['of_which_threaded']} of the {a['trials_missing_first_attempt']} trials that "
        "missed their first attempt threaded later"
    ]
