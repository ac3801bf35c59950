"""One experiment file (``experiments/NAME.toml``): what it asks, how its shards, its run and its
evaluation are made, and, where it has been measured, its committed report.

The experiment files, ``run.py`` and ``table.py`` sit outside the product: nothing under
``dualres`` imports them. This module reads a file into an :class:`Experiment` and turns it into
the product's own commands (dualres-annotate, dualres-export, dualres-train, dualres-eval).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent  # the repository
HERE = Path(__file__).resolve().parent  # experiments/

# the committed run's data, as `make reproduce` (scripts/reproduce.sh) makes it
COMMITTED_WORK = Path("reproduce_out")  # logs/, annotations/, shards/, run/ under it
COMMITTED_RUN = Path("models/proposed")
COMMITTED_EXPORT: tuple[str, ...] = ("--variant", "dual", "--fovea-margin", "48")
COMMITTED_EXPORT += ("--val-fraction", "0.1", "--seed", "0")
GAZE_SOURCES = ("predicted", "oracle")
TABLE_ROWS = ("a", "b", "c", "d", "e", "f", "g")


class ExperimentError(Exception):
    """An experiment file that cannot be read or run; the message names the file and the fix."""


@dataclass(frozen=True)
class Paper:
    pick: float  # % of the paper's 16 trials (Table I)
    thread: float  # %


@dataclass(frozen=True)
class Shards:
    annotate: tuple[str, ...] = ()  # dualres-annotate options beyond the committed ones
    export: tuple[str, ...] = ()  # dualres-export options beyond the committed ones
    variant: str = "dual"  # dualres-export --variant
    # the first N of the 480 logs only (a row whose shards of all 480 would not fit on the disk:
    # a capped run); None: every log
    episodes: int | None = None

    @property
    def committed(self) -> bool:
        """True when these are the committed run's shards (make reproduce's)."""
        return (
            not self.annotate and not self.export and self.variant == "dual"
        ) and self.episodes is None

    def logs(self, folder: Path) -> list[str]:
        """What dualres-annotate and dualres-export read: the folder of logs, or its first
        ``episodes`` logs by the name dualres-sim record gives them."""
        if self.episodes is None:
            return [str(folder)]
        return [str(folder / f"episode_{i:06d}.mcap") for i in range(self.episodes)]

    def export_options(self) -> list[str]:
        options = list(COMMITTED_EXPORT)
        options[options.index("--variant") + 1] = self.variant
        return options + list(self.export)


@dataclass(frozen=True)
class Train:
    preset: str = "proposed"  # dualres.train.presets.PRESETS
    ablation: str = "proposed"  # dualres.train.config.ABLATIONS
    set: tuple[str, ...] = ()  # dualres-train --set FIELD=VALUE, in order
    retrain: tuple[str, ...] = ()  # the networks it changes; the rest are the base run's


@dataclass(frozen=True)
class Dagger:
    """DAgger (docs/train.md): the data the retrained networks learn from, the base run driving
    until the scripted operator takes over (after its miss, or in front of the eye), beside
    demonstrations."""

    demos: int = 160  # the first of the committed run's demonstrations, recorded again (seeds 0..)
    takeovers: int = 105  # dualres-eval --takeover trials
    takeover_seed_offset: int = 210000  # their first seed: no evaluation here uses these
    takeover_max_steps: int = 250
    base: str = str(COMMITTED_RUN)  # the run that drives, and that the other networks come from
    takeover_at: str = "miss"  # dualres-eval --takeover WHEN: miss | approach
    after_takeover: bool = False  # dualres-export --after-takeover: the operator's steps only
    fine_tune: bool = False  # dualres-train --fine-tune: retrain from the base run's weights


@dataclass(frozen=True)
class Evaluation:
    trials: int = 20
    seed_offset: int = 100000  # the first held-out seed (no training episode uses one)
    max_steps: int = 300
    gaze: str = "predicted"  # "predicted" (Algorithm 1) or "oracle"


@dataclass(frozen=True)
class Report:
    file: Path  # relative to the repository
    ran_with: str  # how the committed report was made, exactly


@dataclass(frozen=True)
class Experiment:
    name: str  # the file's stem
    path: Path
    asks: str  # the question, in a line
    row: str | None  # Table I row, a-g; None: not a Table I row
    method: str  # the paper's name for the row (Table I's "Method")
    paper: Paper | None
    shards: Shards
    train: Train | None  # None: evaluate the committed run as it is
    evaluation: Evaluation
    report: Report | None  # None: not run
    notes: tuple[str, ...] = field(default=())
    dagger: Dagger | None = None  # its shards: the base run's takeovers and demonstrations

    def load_report(self) -> dict[str, Any] | None:
        if self.report is None:
            return None
        report: dict[str, Any] = json.loads((ROOT / self.report.file).read_text())
        return report

    def train_config(self) -> Any:
        """The TrainConfig dualres-train resolves for this experiment (preset, ablation, --set)."""
        from dualres.train.overrides import apply_overrides
        from dualres.train.presets import preset_config

        if self.train is None:
            from dualres.train.run_config import load_run_config

            return load_run_config(ROOT / COMMITTED_RUN).train_config()
        config = preset_config(self.train.preset, ablation=self.train.ablation)
        return apply_overrides(config, list(self.train.set))


def _table(data: dict[str, Any], key: str, path: Path) -> dict[str, Any]:
    value = data.pop(key, {})
    if not isinstance(value, dict):
        raise ExperimentError(f"{path}: [{key}] must be a table")
    return value


def _strings(value: Any, key: str, path: Path) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ExperimentError(f"{path}: {key} must be a list of strings, got {value!r}")
    return tuple(value)


def _known(table: dict[str, Any], keys: set[str], where: str, path: Path) -> None:
    unknown = sorted(set(table) - keys)
    if unknown:
        raise ExperimentError(f"{path}: unknown key(s) {unknown} in {where}; known: {sorted(keys)}")


def _shards(table: dict[str, Any], path: Path) -> Shards:
    shards = Shards(
        annotate=_strings(table.get("annotate", []), "[shards] annotate", path),
        export=_strings(table.get("export", []), "[shards] export", path),
        variant=table.get("variant", "dual"),
        episodes=table.get("episodes"),
    )
    if shards.episodes is not None and (
        not isinstance(shards.episodes, int) or shards.episodes < 2
    ):
        raise ExperimentError(
            f"{path}: [shards] episodes must be a whole number of logs, at least 2 (one for "
            f"validation), got {shards.episodes!r}"
        )
    return shards


def load(path: Path) -> Experiment:
    """Read and check one experiment file; every problem is named with the file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ExperimentError(f"{path}: {e}") from e
    shards_t = _table(data, "shards", path)
    train_t = _table(data, "train", path) if "train" in data else None
    eval_t = _table(data, "eval", path)
    report_t = _table(data, "report", path) if "report" in data else None
    paper_t = _table(data, "paper", path) if "paper" in data else None
    dagger_t = _table(data, "dagger", path) if "dagger" in data else None
    _known(data, {"asks", "row", "method", "notes"}, "the top level", path)
    _known(shards_t, {"annotate", "export", "variant", "episodes"}, "[shards]", path)
    _known(eval_t, {"trials", "seed_offset", "max_steps", "gaze"}, "[eval]", path)
    row = data.get("row")
    if row is not None and row not in TABLE_ROWS:
        raise ExperimentError(f"{path}: row must be one of {', '.join(TABLE_ROWS)}, got {row!r}")
    shards = _shards(shards_t, path)
    train = None
    if train_t is not None:
        _known(train_t, {"preset", "ablation", "set", "retrain"}, "[train]", path)
        train = Train(
            preset=train_t.get("preset", "proposed"),
            ablation=train_t.get("ablation", "proposed"),
            set=_strings(train_t.get("set", []), "[train] set", path),
            retrain=_strings(train_t.get("retrain", []), "[train] retrain", path),
        )
    evaluation = Evaluation(**eval_t)
    if evaluation.gaze not in GAZE_SOURCES:
        raise ExperimentError(
            f"{path}: [eval] gaze must be predicted or oracle, got {evaluation.gaze!r}"
        )
    report = None
    if report_t is not None:
        _known(report_t, {"file", "ran_with"}, "[report]", path)
        report = Report(Path(report_t["file"]), report_t["ran_with"])
        if not (ROOT / report.file).is_file():
            raise ExperimentError(f"{path}: [report] file {report.file} does not exist")
    paper = None
    if paper_t is not None:
        _known(paper_t, {"pick", "thread"}, "[paper]", path)
        paper = Paper(float(paper_t["pick"]), float(paper_t["thread"]))
    dagger = None
    if dagger_t is not None:
        _known(dagger_t, set(Dagger.__dataclass_fields__), "[dagger]", path)
        dagger = Dagger(**dagger_t)
        if train is None or not train.retrain:
            raise ExperimentError(
                f"{path}: [dagger] needs [train] retrain: the networks it retrains"
            )
    return Experiment(
        name=path.stem,
        path=path,
        asks=data["asks"],
        row=row,
        method=data.get("method", path.stem),
        paper=paper,
        shards=shards,
        train=train,
        evaluation=evaluation,
        report=report,
        notes=_strings(data.get("notes", []), "notes", path),
        dagger=dagger,
    )


def load_all(folder: Path = HERE) -> list[Experiment]:
    """Every experiment file of a folder, Table I rows first in the paper's order."""
    experiments = [load(p) for p in sorted(folder.glob("*.toml"))]
    order = {name: i for i, name in enumerate(_PAPER_ORDER)}
    return sorted(experiments, key=lambda e: (order.get(e.name, len(order)), e.name))


# Table I's rows top to bottom (the paper, Table I)
_PAPER_ORDER = (
    "proposed",
    "no_gaze_128x72",
    "no_gaze_1280x720",
    "no_action_separation",
    "threshold_mu1",
    "threshold_mu1_plus_sigma1",
    "threshold_mu2_minus_half_sigma2",
    "threshold_mu2",
    "fast_from_fovea",
    "fast_from_fovea_periphery",
    "slow_from_fovea_periphery",
    "one_network_standard_recovery",
    "no_recovery_step_predictor",
    "half_resolution",
    "left_camera_only",
)
