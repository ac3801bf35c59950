"""scripts/reproduce_dagger.sh: the DAgger runs of models/ rebuilt by the recipe that made them.
Its takeovers are the seeds the committed runs learned from, and at a tiny budget every stage
runs and hands the next one what it reads."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "reproduce_dagger.sh"
COMMITTED = REPO / "models" / "proposed_dagger_gaze_refine"
RUNS = (
    "proposed_dagger",
    "proposed_dagger_approach",
    "proposed_dagger_second_round",
    "proposed_dagger_gaze_refine",
)
# two approach takeovers the operator never took over, left out of the committed every-step
# exports by hand (the script's header says so)
LEFT_OUT_BY_HAND = {220045, 220087}


def _full_budget(text: str) -> dict[str, list[int]]:
    """The full budget's counts (the ``else`` branch of the SMOKE switch): a name's number, or
    the trials of each process of a takeover."""
    branch = text[text.index("\nelse\n") : text.index("\nfi\n")]
    found = {k: [int(v)] for k, v in re.findall(r"(\w+)=(\d+)\b(?!\))", branch)}
    found |= {k: [int(x) for x in v.split()] for k, v in re.findall(r"(\w+)=\(([\d ]+)\)", branch)}
    return found


def test_the_takeovers_are_the_seeds_the_committed_runs_learned_from() -> None:
    text = SCRIPT.read_text(encoding="utf-8")
    budget = _full_budget(text)
    takeovers = re.findall(
        r'^takeover "[^"]+" "[^"]+" (\w+) (\d+) "\$\w+" "\$\{(\w+)\[@\]\}"', text, re.M
    )
    seeds: set[int] = set()
    for _when, offset, parts in takeovers:
        seeds |= set(range(int(offset), int(offset) + sum(budget[parts])))
    config = json.loads((COMMITTED / "config.json").read_text())
    learned = set(config["training_seeds"])
    # the base run's 480 demonstrations are among them (its networks are taken as they are)
    assert learned - set(range(480)) == seeds - LEFT_OUT_BY_HAND
    assert set(range(budget["DEMOS"][0])) <= learned
    assert [w for w, *_ in takeovers] == ["miss", "approach", "approach", "miss", "miss"]


def _processes(run: str) -> list[int]:
    """The first seed of each process of the takeovers that made a committed run's shards: the
    seed minus the trial number in each log's name."""
    config = json.loads((REPO / "models" / run / "config.json").read_text())
    split = config["shard_manifest"]["split"]
    starts = set()
    for name in split["train"] + split.get("val", []):
        if m := re.fullmatch(r"trial_(\d+)_seed(\d+)", name):
            starts.add(int(m.group(2)) - int(m.group(1)))
    return sorted(starts)


def test_the_takeovers_run_in_the_committed_runs_processes() -> None:
    budget = _full_budget(SCRIPT.read_text(encoding="utf-8"))

    def starts(offset: int, parts: str) -> list[int]:
        counts = budget[parts]
        return [offset + sum(counts[:i]) for i in range(len(counts))]

    assert _processes("proposed_dagger") == starts(210000, "MISSES")
    assert _processes("proposed_dagger_approach") == starts(220000, "TAKEOVERS")
    assert _processes("proposed_dagger_gaze_refine") == sorted(
        starts(210000, "MISSES_AGAIN")
        + starts(220000, "TAKEOVERS")
        + starts(230000, "TAKEOVERS")
        + starts(260000, "TAKEOVERS")
    )


@pytest.mark.slow
def test_every_stage_runs_at_a_tiny_budget(tmp_path: Path) -> None:
    env = dict(os.environ, SMOKE="1", WORK=str(tmp_path), MUJOCO_GL="egl")
    done = subprocess.run(
        ["bash", str(SCRIPT)], env=env, cwd=REPO, capture_output=True, text=True, timeout=1500
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    out = tmp_path / "dagger"
    bases = {}
    for name in RUNS:
        config = json.loads((out / name / "config.json").read_text())
        assert (out / name / "checkpoints" / "slow.pt").is_file()
        bases[name] = Path(config["base"]).name
    assert bases["proposed_dagger_approach"] == "proposed_dagger"
    assert bases["proposed_dagger_gaze_refine"] == "proposed_dagger_second_round"
    second = json.loads((out / "proposed_dagger_second_round" / "config.json").read_text())
    assert second["networks"]["recovery_classifier"]["epochs"] == 40
    report = json.loads((out / RUNS[-1] / "eval" / "report.json").read_text())
    committed = json.loads((COMMITTED / "eval" / "report.json").read_text())
    assert report["seeds"] == committed["seeds"][:2]
    plans = {d.name: json.loads((d / "plan.json").read_text()) for d in out.glob("*_[ab]")}
    plans |= {d.name: json.loads((d / "plan.json").read_text()) for d in out.glob("*/*_[ab]")}
    assert plans["round1_miss_a"]["seeds"][0] == 210000
    assert plans["approach2_b"]["seeds"][0] == 230001
    assert plans["own_miss_a"]["seeds"][0] == 260000
    assert plans["miss_again_a"]["seeds"] == [210000, 210001]
    assert "the committed run's networks and this rebuild's" in done.stdout
