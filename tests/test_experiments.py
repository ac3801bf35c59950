"""experiments/: every experiment file resolves to a valid training config through the presets,
every Table I row has one, the runner never writes under models/, and docs/results.md embeds
exactly the Table I that experiments/table.py generates."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

from dualres.train.config import ABLATIONS, TrainConfig, network_specs
from dualres.train.presets import PRESETS

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"
# Table I of the paper, row by row: the ablation each of its 14 lines is
TABLE_I = {
    "proposed": "a",
    "no_gaze_128x72": "b",
    "no_gaze_1280x720": "b",
    "no_action_separation": "c",
    "threshold_mu1": "c",
    "threshold_mu1_plus_sigma1": "c",
    "threshold_mu2_minus_half_sigma2": "c",
    "threshold_mu2": "c",
    "fast_from_fovea": "d",
    "fast_from_fovea_periphery": "d",
    "slow_from_fovea_periphery": "d",
    "one_network_standard_recovery": "e",
    "no_recovery_step_predictor": "e",
    "half_resolution": "f",
    "left_camera_only": "g",
}


def _module(name: str) -> ModuleType:
    """experiments/NAME.py, imported as the scripts import each other (the folder on sys.path)."""
    if str(EXPERIMENTS) not in sys.path:
        sys.path.insert(0, str(EXPERIMENTS))
    return importlib.import_module(name)


experiment = _module("experiment")
FILES = sorted(EXPERIMENTS.glob("*.toml"))


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_experiment_file_resolves_to_a_training_config(path: Path) -> None:
    exp = experiment.load(path)
    config = exp.train_config()
    assert isinstance(config, TrainConfig)
    TrainConfig.from_dict(config.to_dict())  # every field checked as a run's config.json is
    if exp.train is not None:
        assert exp.train.preset in PRESETS
        assert exp.train.ablation in ABLATIONS
        assert exp.name == exp.train.ablation or exp.row is None
        needed = set(network_specs(config))
        assert set(exp.train.retrain) <= needed, f"{path}: retrains a network it has not"
    if exp.report is not None:
        report = exp.load_report()
        assert len(report["per_trial"]) == exp.evaluation.trials == report["trials"]
        assert report["seeds"][0] == exp.evaluation.seed_offset
        assert report["max_steps"] == exp.evaluation.max_steps
        assert report["gaze"] == exp.evaluation.gaze
        text = (REPO / exp.report.file).read_text()
        assert '"/' not in text, f"{exp.report.file}: an absolute path of a machine"


def test_every_table_i_row_has_an_experiment_file() -> None:
    rows = {e.name: e.row for e in experiment.load_all() if e.row is not None}
    assert rows == TABLE_I


def test_the_proposed_experiment_is_the_committed_run() -> None:
    """Table I (a) resolves to the config models/proposed was trained with."""
    from dualres.train.run_config import load_run_config

    committed = load_run_config(REPO / "models/proposed").train_config()
    proposed = experiment.load(EXPERIMENTS / "proposed.toml").train_config()
    for network in network_specs(proposed):
        ours = proposed.for_network(network).to_dict()
        theirs = committed.for_network(network).to_dict()
        # the committed config.json records the last training call (the 20-epoch networks)
        ours.pop("networks"), theirs.pop("networks")
        if network in ("gaze", "slow", "gaze_refine"):
            assert ours == theirs, network


def test_a_bad_experiment_file_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('asks = "?"\nrow = "z"\n[shards]\n[eval]\n')
    with pytest.raises(experiment.ExperimentError, match=r"bad.toml: row must be one of"):
        experiment.load(bad)
    bad.write_text('asks = "?"\n[shards]\n[eval]\nstep = 3\n')
    with pytest.raises(experiment.ExperimentError, match=r"unknown key\(s\) \['step'\]"):
        experiment.load(bad)


def test_runner_refuses_an_output_under_models(capsys: pytest.CaptureFixture[str]) -> None:
    run = _module("run")
    for out in ("models/x", "models", str(REPO / "models/proposed/exp")):
        code = run.main([str(EXPERIMENTS / "proposed.toml"), "-o", out, "--dry-run"])
        assert code == 2
        assert "under models/" in capsys.readouterr().err


def test_runner_plans_the_product_commands(tmp_path: Path) -> None:
    """A threshold row annotates and exports its own shards, then trains the networks its labels
    change and takes the others from the base run; a row on the committed shards reuses it."""
    run = _module("run")
    exp = experiment.load(EXPERIMENTS / "threshold_mu1.toml")
    planned = run.stages(exp, tmp_path / "out", Path("reproduce_out"), Path("reproduce_out/run"))
    names = [name for name, _, _ in planned]
    assert names == ["annotate", "export", "train", "evaluate"]
    commands = {name: command for name, _, command in planned}
    assert commands["annotate"][-4:-2] == ["--threshold", "mu1"]
    train = commands["train"]
    assert "--reuse" not in train and "--resume" not in train
    assert train[train.index("--base") + 1] == "reproduce_out/run"
    assert train[train.index("--networks") + 1] == "fast,slow,recovery,speed_classifier"
    assert train[train.index("--ablation") + 1] == "threshold_mu1"
    evaluate = commands["evaluate"]
    assert evaluate[evaluate.index("--max-steps") + 1] == "300"
    # the committed shards serve an experiment that changes no label or image
    exp = experiment.load(EXPERIMENTS / "no_action_separation.toml")
    planned = run.stages(exp, tmp_path / "out", Path("reproduce_out"), Path("reproduce_out/run"))
    assert [name for name, _, _ in planned] == ["train", "evaluate"]
    train = planned[0][2]
    assert train[train.index("--networks") + 1] == "slow" and "--reuse" not in train
    # nothing to retrain: every network must be identical to one of the base run's
    exp = experiment.load(EXPERIMENTS / "no_recovery_step_predictor.toml")
    planned = run.stages(exp, tmp_path / "out", Path("reproduce_out"), Path("reproduce_out/run"))
    assert "--reuse" in planned[0][2] and "--base" not in planned[0][2]
    # [shards] export: options the row's own export adds to the committed ones
    exp = experiment.load(EXPERIMENTS / "half_resolution.toml")
    assert not exp.shards.committed
    planned = run.stages(exp, tmp_path / "out", Path("reproduce_out"), Path("reproduce_out/run"))
    export = {name: command for name, _, command in planned}["export"]
    assert export[export.index("--variant") + 1] == "half" and "--reduced-decode" in export


def test_runner_asks_for_the_inputs_its_stages_read(tmp_path: Path) -> None:
    """A threshold row annotates the logs itself, so the logs are enough; a row that exports
    from the committed labels also needs their annotations, one on the committed shards those."""
    run = _module("run")
    work, base = tmp_path / "work", tmp_path / "base"
    (work / "logs").mkdir(parents=True)
    base.mkdir()
    run.check_inputs(experiment.load(EXPERIMENTS / "threshold_mu2.toml"), work, base)
    with pytest.raises(experiment.ExperimentError, match=r"needs .*work/annotations; run"):
        run.check_inputs(experiment.load(EXPERIMENTS / "left_camera_only.toml"), work, base)
    with pytest.raises(experiment.ExperimentError, match=r"needs .*work/shards; run"):
        run.check_inputs(experiment.load(EXPERIMENTS / "no_action_separation.toml"), work, base)
    with pytest.raises(experiment.ExperimentError, match=r"needs .*/x; run"):
        run.check_inputs(experiment.load(EXPERIMENTS / "threshold_mu2.toml"), work, tmp_path / "x")


def test_results_page_embeds_the_generated_table_i() -> None:
    table = _module("table")
    page = (REPO / "docs/results.md").read_text()
    assert table.embedded(page) == table.render(), (
        "docs/results.md's Table I is not experiments/table.py's output; run "
        "python experiments/table.py --write docs/results.md"
    )


def test_results_page_stays_a_page_about_the_present() -> None:
    # under 250 lines: the committed runs, Table I, the ladder, the findings, how to reproduce
    lines = (REPO / "docs/results.md").read_text().splitlines()
    assert len(lines) < 250, f"docs/results.md has {len(lines)} lines; keep it under 250"


def test_table_i_says_not_run_without_a_report(tmp_path: Path) -> None:
    table = _module("table")
    rows = {e.name: table.row(e) for e in experiment.load_all() if e.row is not None}
    assert "| 20/20 (84-100 %) | 14/20 (48-85 %) |" in rows["proposed"]
    text = (EXPERIMENTS / "left_camera_only.toml").read_text()
    unmeasured = tmp_path / "left_camera_only.toml"
    unmeasured.write_text(text[: text.index("[report]")])  # the same row before it has run
    row = table.row(experiment.load(unmeasured))
    assert "| not run | not run | not run |" in row and "68.75 % / 12.50 %" in row


def test_runner_resumes_where_it_stopped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Finished stages are skipped on a rerun; the experiment file lands beside the outputs."""
    run = _module("run")
    exp = experiment.load(EXPERIMENTS / "threshold_mu1.toml")
    out = tmp_path / "out"
    calls: list[str] = []

    def fake_run(command: list[str], check: bool) -> None:
        calls.append(Path(command[0]).name)
        if Path(command[0]).name == "dualres-eval":
            report = experiment.load(EXPERIMENTS / "proposed.toml").load_report()
            (out / "eval").mkdir(parents=True)
            (out / "eval" / "report.json").write_text(json.dumps(report))
        if Path(command[0]).name == "dualres-train":
            raise run.subprocess.CalledProcessError(1, command)

    monkeypatch.setattr(run.subprocess, "run", fake_run)
    args = [str(EXPERIMENTS / "threshold_mu1.toml"), "-o", str(out)]
    work = ["--work", str(tmp_path / "work")]
    (tmp_path / "work" / "logs").mkdir(parents=True)
    (tmp_path / "work" / "annotations").mkdir()
    (tmp_path / "work" / "run").mkdir()
    assert run.main(args + work) == 1  # training failed: annotate and export are kept
    assert calls == ["dualres-annotate", "dualres-export", "dualres-train"]
    assert "run the same command again" in capsys.readouterr().err
    assert (out / "experiment.toml").read_text() == exp.path.read_text()
    calls.clear()
    monkeypatch.setattr(run, "stages", _train_succeeds(run.stages))
    assert run.main(args + work) == 0
    assert calls == ["dualres-eval"]  # annotate, export and (now) train were done
    assert "committed run" in capsys.readouterr().out


def _train_succeeds(stages):  # type: ignore[no-untyped-def]
    """The stages with training marked done, as a finished dualres-train leaves them."""

    def wrapped(exp, out, work, base):  # type: ignore[no-untyped-def]
        planned = stages(exp, out, work, base)
        for name, done, _ in planned:
            if name == "train":
                done.touch()
        return planned

    return wrapped


def test_experiments_readme_lists_every_experiment() -> None:
    readme = (EXPERIMENTS / "README.md").read_text()
    for path in FILES:
        assert (
            f"python experiments/run.py experiments/{path.name} -o work/exp/{path.stem}" in readme
        )


def test_a_dagger_experiment_records_its_own_data_and_retrains_on_the_committed_run(
    tmp_path: Path,
) -> None:
    run = _module("run")
    exp = experiment.load(EXPERIMENTS / "dagger_recovery.toml")
    assert exp.dagger is not None
    planned = run.stages(exp, tmp_path / "out", tmp_path / "work", tmp_path / "base")
    names = [name for name, _, _ in planned]
    assert names == [
        "record demonstrations",
        "take over",
        "annotate",
        "export",
        "train",
        "evaluate",
    ]
    commands = {name: command for name, _, command in planned}
    takeover = commands["take over"]
    assert "--takeover" in takeover
    assert takeover[takeover.index("--seed-offset") + 1] == str(exp.dagger.takeover_seed_offset)
    train = commands["train"]
    assert train[train.index("--networks") + 1] == ",".join(exp.train.retrain)
    assert Path(train[train.index("--base") + 1]).resolve() == (REPO / "models" / "proposed")
    assert "--reuse" not in train
    assert commands["export"][1:3] == [
        str(tmp_path / "out" / "demos"),
        str(tmp_path / "out" / "takeover" / "rollouts"),
    ]
    # its takeover seeds, tuning seeds and held-out seeds are three sets
    d, e = exp.dagger, exp.evaluation
    takeovers = set(range(d.takeover_seed_offset, d.takeover_seed_offset + d.takeovers))
    assert not takeovers & set(range(e.seed_offset, e.seed_offset + e.trials))
    assert not takeovers & set(range(300000, 300060))


@pytest.mark.parametrize(
    "name", [e.stem for e in sorted(EXPERIMENTS.glob("*.toml")) if e.stem in TABLE_I]
)
def test_the_networks_a_row_takes_from_the_committed_run_are_the_ones_it_would_build(
    name: str,
) -> None:
    """A Table I row retrains [train] retrain and copies the rest from the base run (dualres-train
    --base): each copied network must be the one the row's config builds (its inputs, trunk,
    row selection and sizes), or the row would evaluate a network it never asked for. Whether
    its rows hold other data (a threshold's labels, half-resolution crops) the file's retrain
    list says."""
    from dualres.train.checkpoint import load_checkpoint
    from dualres.train.networks import model_args

    exp = experiment.load(EXPERIMENTS / f"{name}.toml")
    if exp.train is None:
        return
    config = exp.train_config()
    committed = REPO / "models" / "proposed" / "checkpoints"
    for net, spec in network_specs(config).items():
        if net in exp.train.retrain:
            continue
        args = dict(load_checkpoint(committed / f"{net}.pt")["model_args"])
        args.pop("proprio_stats", None)  # measured on the shards, not chosen by the config
        shapes = {k: (int(v[0]), int(v[1])) for k, v in args["image_shapes"].items()}
        assert model_args(spec, int(args["in_channels"]), shapes, config) == args, (
            f"{name}: {net} is taken from the committed run but the row builds another; "
            "add it to [train] retrain"
        )


def test_experiments_readme_links_each_committed_report() -> None:
    """The README's last column: the experiment's [report] file, or "not run" without one."""
    readme = (EXPERIMENTS / "README.md").read_text()
    for path in FILES:
        exp = experiment.load(path)
        command = f"`python experiments/run.py experiments/{path.name} -o work/exp/{path.stem}`"
        row = next(line for line in readme.splitlines() if command in line)
        cell = row.rstrip(" |").rsplit("| ", 1)[-1]
        if exp.report is None:
            assert cell == "not run", path.stem
        else:
            link = Path(cell.split("](", 1)[1].rstrip(")"))
            assert (EXPERIMENTS / link).resolve() == (REPO / exp.report.file).resolve(), path.stem


def test_a_capped_row_exports_only_its_first_logs(tmp_path: Path) -> None:
    """``[shards] episodes = N`` exports the first N of the 480 logs, by dualres-sim's names,
    and asks for exactly those logs."""
    run = _module("run")
    text = (EXPERIMENTS / "left_camera_only.toml").read_text()
    capped = tmp_path / "left_camera_only.toml"
    capped.write_text(text.replace('variant = "mono"', 'variant = "mono"\nepisodes = 3'))
    exp = experiment.load(capped)
    assert not exp.shards.committed
    work, base = tmp_path / "work", tmp_path / "base"
    planned = {name: cmd for name, _, cmd in run.stages(exp, tmp_path / "out", work, base)}
    export = planned["export"]
    logs = [Path(a).name for a in export[1 : export.index("--annotations")]]
    assert logs == ["episode_000000.mcap", "episode_000001.mcap", "episode_000002.mcap"]
    for p in (work / "logs", work / "annotations", base):
        p.mkdir(parents=True, exist_ok=True)
    for i in range(2):
        (work / "logs" / f"episode_{i:06d}.mcap").write_bytes(b"")
    with pytest.raises(experiment.ExperimentError, match=r"needs .*episode_000002\.mcap; run"):
        run.check_inputs(exp, work, base)
    (work / "logs" / "episode_000002.mcap").write_bytes(b"")
    run.check_inputs(exp, work, base)
    capped.write_text(text.replace('variant = "mono"', 'variant = "mono"\nepisodes = 1'))
    with pytest.raises(experiment.ExperimentError, match=r"episodes must be a whole number"):
        experiment.load(capped)


def test_runner_deletes_its_own_shards_once_trained(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--delete-shards``: OUT/shards go once the training is done and a rerun skips to the
    evaluation; a rerun that must train again exports them again. WORK's shards are never
    touched (a row on the committed shards has none of its own)."""
    run = _module("run")
    out, work = tmp_path / "out", tmp_path / "work"
    calls: list[str] = []

    def fake_run(command: list[str], check: bool) -> None:
        tool = Path(command[0]).name
        calls.append(tool)
        if tool == "dualres-export":
            (out / "shards").mkdir()
            (out / "shards" / "manifest.json").write_text("{}")
        if tool == "dualres-eval":
            report = experiment.load(EXPERIMENTS / "proposed.toml").load_report()
            folder = Path(command[command.index("-o") + 1])
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "report.json").write_text(json.dumps(report))

    monkeypatch.setattr(run.subprocess, "run", fake_run)
    for sub in ("logs", "annotations", "run", "shards"):
        (work / sub).mkdir(parents=True)
    args = [str(EXPERIMENTS / "left_camera_only.toml"), "-o", str(out), "--work", str(work)]
    assert run.main([*args, "--delete-shards"]) == 0
    assert calls == ["dualres-export", "dualres-train", "dualres-eval"]
    assert not (out / "shards").exists() and (out / ".exported").exists()
    calls.clear()
    (out / ".trained").unlink()
    assert run.main([*args, "--delete-shards"]) == 0
    assert calls == ["dualres-export", "dualres-train"]  # the evaluation's report is there
    assert not (out / "shards").exists()
    calls.clear()
    committed = [str(EXPERIMENTS / "no_action_separation.toml"), "-o", str(tmp_path / "other")]
    assert run.main([*committed, "--work", str(work), "--delete-shards"]) == 0
    assert calls == ["dualres-train", "dualres-eval"] and (work / "shards").is_dir()
