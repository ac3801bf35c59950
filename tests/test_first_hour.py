"""The first hour of a new user: the demo's result block, every command's help, committed files
that name no machine's absolute paths, how long the README's two commands take and what
`make test` shows while it runs."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
COMMITTED_REPORT = REPO / "models" / "proposed_dagger_gaze_refine" / "eval" / "report.json"


def _demo_result() -> Any:
    spec = importlib.util.spec_from_file_location("demo_result", REPO / "scripts/demo_result.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _report(seeds: list[int], picks: set[int], run: str = "models/proposed") -> dict[str, Any]:
    n = len(seeds)
    trials = [
        {"seed": s, "pick_success": s in picks, "thread_success": False, "steps": 3} for s in seeds
    ]
    k = len(picks & set(seeds))
    return {
        "run": run,
        "ablation": "proposed",
        "trials": n,
        "seeds": seeds,
        "max_steps": 300,
        "pick": {"successes": k, "rate": k / n, "ci95": [0.0089, 0.2361]},
        "thread": {"successes": 0, "rate": 0.0, "ci95": [0.0, 0.1611]},
        "per_trial": trials,
    }


def test_the_demo_replays_the_committed_pick() -> None:
    demo = _demo_result()
    assert demo.replay_seeds(_report(list(range(100, 120)), {109})) == [109, 100]
    assert demo.replay_seeds(_report(list(range(100, 120)), set())) == [100, 101]


def test_the_result_block_reads_the_reports(tmp_path: Path) -> None:
    demo = _demo_result()
    committed = tmp_path / "report.json"
    committed.write_text(json.dumps(_report(list(range(100, 120)), {109})))
    out = tmp_path / "demo_out"
    (out / "eval_committed").mkdir(parents=True)
    (out / "eval").mkdir()
    replay = _report([109, 100], {109})
    (out / "eval_committed" / "report.json").write_text(json.dumps(replay))
    quick = _report([100, 101], set(), run=f"{out}/run")
    (out / "eval" / "report.json").write_text(json.dumps(quick))
    text = demo.block(out, committed)
    assert "pick 1/20 (5 %, 95 % interval 1-24 %), thread 0/20 (0 %, 95 % interval 0-16 %)" in text
    assert "on 20 held-out seeds 100-119, at most 300 steps each" in text
    assert "dualres-eval models/proposed --trials 20 --max-steps 300 --seed-offset 100;" in text
    assert "seed 109 pick yes, thread no; seed 100 pick no, thread no: as the report says" in text
    assert "evaluated on seeds 100, 101" in text and "pick 0/2" in text
    assert "--serve-web --bind 127.0.0.1" in text


def test_the_result_block_agrees_with_the_committed_report(tmp_path: Path) -> None:
    report = json.loads(COMMITTED_REPORT.read_text())
    text = _demo_result().block(tmp_path, COMMITTED_REPORT)
    n = report["trials"]
    assert f"pick {report['pick']['successes']}/{n} " in text
    assert f"thread {report['thread']['successes']}/{n} " in text
    run = COMMITTED_REPORT.parent.parent  # the folder the report lies in, not where it ran
    assert f"The committed run {run}/" in text
    assert (
        f"dualres-eval {run} --trials {n} --max-steps {report['max_steps']} --seed-offset" in text
    )
    assert f"--seed-offset {report['seeds'][0]};" in text


def _scripts() -> dict[str, str]:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("command", ["dualres-train", "dualres-eval"])
def test_train_and_eval_help_do_not_import_torch(command: str) -> None:
    """--help answers without torch (5.6 s with it; timings belong in bench/)."""
    module = _scripts()[command].split(":")[0]
    code = (
        "import contextlib, io, sys\n"
        f"from {module} import build_parser\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out, contextlib.suppress(SystemExit):\n"
        "    build_parser().parse_args(['--help'])\n"
        "assert 'usage:' in out.getvalue()\n"
        "print('torch' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False", done.stderr


def test_help_lists_the_names() -> None:
    from dualres.train import cli_train
    from dualres.train.config import ALL_NETWORKS
    from dualres.train.presets import PRESETS

    text = cli_train.build_parser().format_help().replace("\n", " ")
    text = " ".join(text.split())
    for name in ALL_NETWORKS:
        assert name in text.split("--networks NAMES", 1)[1]
    for preset in PRESETS:
        assert f"{preset}: " in text
    assert "see train/config.py" not in text
    assert "-q, --quiet" in text


def _absolute_paths(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value] if value.startswith(("/work/", "/home/", "/tmp/", "/root/")) else []
    if isinstance(value, dict):
        return [p for v in value.values() for p in _absolute_paths(v)]
    if isinstance(value, list):
        return [p for v in value for p in _absolute_paths(v)]
    return []


def test_committed_reports_record_relative_paths() -> None:
    files = sorted((REPO / "models").rglob("*.json")) + sorted((REPO / "docs").rglob("*.json"))
    assert COMMITTED_REPORT in files
    found = {
        str(f.relative_to(REPO)): paths[:2]
        for f in files
        if (paths := _absolute_paths(json.loads(f.read_text())))
    }
    assert found == {}


def test_the_readme_says_how_long_the_two_commands_take() -> None:
    text = " ".join((REPO / "README.md").read_text(encoding="utf-8").split())
    assert "on a 2-core CPU" in text
    assert re.search(r"`make demo` takes about \d+ min, [\d.]+ of them the set-up", text)
    assert re.search(r"`make test` about \d+ min", text)


def _make_recipe(target: str) -> list[str]:
    """The command lines of a Makefile target, ``$(BIN)`` and the like left as written."""
    lines = (REPO / "Makefile").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"{target}:"))
    recipe = []
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        recipe.append(line.strip())
    return recipe


def test_make_test_shows_each_test_file_with_a_count() -> None:
    assert (REPO / ".ci" / "run").read_text().strip().endswith("make test")
    makefile = (REPO / "Makefile").read_text().splitlines()
    assert "pytest" in next(line for line in makefile if line.startswith("test:")).split()
    (line,) = _make_recipe("pytest")
    words = line.split()
    assert words[0] == "$(BIN)/pytest"
    one_file = "tests/dualres_data/test_run_lock.py"
    done = subprocess.run(
        [sys.executable, "-m", "pytest", *words[1:], "-p", "no:cacheprovider", one_file],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stdout[-2000:]
    assert re.search(rf"^{re.escape(one_file)} \.+ +\[\d+/\d+\]$", done.stdout, re.M), done.stdout


def test_the_cli_promises_name_tests_that_exist() -> None:
    text = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    section = text.split("## Promises", 1)[1].split("\n## ", 1)[0]
    for promise in ("Options only as spelled in full", "Ctrl-C and SIGTERM", "ends with examples"):
        assert promise in section
    named = set(re.findall(r"`(tests/[\w/]+\.py)`", section))
    assert len(named) >= 6
    assert sorted(p for p in named if not (REPO / p).is_file()) == []


def test_make_reproduce_says_its_stages_and_their_times_before_it_starts() -> None:
    """scripts/reproduce.sh prints its plan (each stage with its measured time) before its
    first command runs, and its total agrees with models/README.md."""
    script = (REPO / "scripts" / "reproduce.sh").read_text(encoding="utf-8")
    plan_at, first_command = script.index("cat <<PLAN"), script.index("dualres-sim record")
    assert plan_at < first_command
    plan = script[plan_at : script.index("\nPLAN\n", plan_at)].splitlines()[1:]
    assert "2 h 55 min measured on a 2-core CPU" in plan[0]
    stages = [line.split()[0] for line in plan[1:]]
    assert stages == ["1", "2", "3", "4", "5"]
    assert all(" about " in line or " under " in line for line in plan[1:])
    assert "2 h 55 min" in (REPO / "models" / "README.md").read_text(encoding="utf-8")
