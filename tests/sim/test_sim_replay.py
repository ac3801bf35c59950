"""The action convention closes the loop: the per-step actions that annotate/export derive from a
recorded log (pose deltas, rotation vector in the base frame) replayed open-loop in the
environment reproduce the recorded end-effector track and the task outcome. If export and the
environment disagreed on the convention, no policy could learn from the logs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from dualres.data.cli.interrupt import continue_command
from dualres.data.contract import EpisodeMetadata
from dualres.data.io.episode import load_episode
from dualres.data.labels.segmentation import pose_delta_actions
from dualres.data.records import TaskEvent
from dualres.sim import cli
from dualres.sim.config import SimConfig, TeleopConfig, config_dict
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.record import record_episode
from dualres.sim.replay import recorded_outcome, sim_config_from_dict

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "dualres_data"))
from logfactory import write_log  # noqa: E402 (a log written by hand, not by the simulator)

SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"


def test_replaying_logged_actions_reproduces_the_episode(tmp_path: Path) -> None:
    seed = 3  # misses once, then threads: exercises grasp, lift, retreat and insertion
    summary = record_episode(tmp_path / "ep.mcap", seed, SimConfig(width=64, height=36))
    assert summary.thread_success
    ep = load_episode(tmp_path / "ep.mcap")
    actions = pose_delta_actions(ep.ee_position, ep.ee_orientation)

    env = NeedleThreadingEnv(SimConfig(render=False))
    env.reset(seed)
    errors, angle_errors = [], []
    for step in range(len(ep) - 1):
        pos, quat = env.ee_pose()
        errors.append(float(np.linalg.norm(pos - ep.ee_position[step])))
        angle_errors.append(1.0 - abs(float(np.dot(quat, ep.ee_orientation[step]))))
        env.step(actions[step], ep.gripper_command[step])
    env.close()
    assert max(errors) < 1e-6  # m
    assert max(angle_errors) < 1e-9
    assert env.pick_success and env.thread_success


def test_a_recorded_configuration_reads_back_as_the_one_recorded() -> None:
    config = SimConfig(
        width=64,
        height=36,
        clearance_m=0.0012,
        teleop=TeleopConfig(failure_rate=0.2, dart_noise=0.5, miss_offset_m=(0.003, 0.006)),
    )
    assert sim_config_from_dict(json.loads(json.dumps(config_dict(config)))) == config
    assert sim_config_from_dict(config_dict(SimConfig())) == SimConfig()


def test_dualres_sim_replay_reproduces_recorded_logs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = SimConfig(width=64, height=36, teleop=TeleopConfig(dart_noise=0.5))
    logs = [tmp_path / f"ep{seed}.mcap" for seed in (3, 4)]
    recorded = [record_episode(p, seed, config) for p, seed in zip(logs, (3, 4), strict=True)]
    assert cli.main(["replay", *map(str, logs), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["seed"] for r in doc["logs"]] == [3, 4]
    for replayed, summary in zip(doc["logs"], recorded, strict=True):
        assert replayed["thread_success"] == summary.thread_success
        assert replayed["recorded_thread"] == summary.thread_success
        assert replayed["max_position_error_mm"] < 1e-3
    threads = sum(s.thread_success for s in recorded)
    assert doc["thread"]["successes"] == threads and doc["outcome_differs"] == []
    assert cli.main(["replay", str(logs[0])]) == 0
    captured = capsys.readouterr()
    assert "replayed 1 log: pick 1/1" in captured.out
    assert f"{logs[0]}: seed 3" in captured.err


def test_replaying_a_log_the_simulator_did_not_record_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write_log(tmp_path / "robot.mcap", metadata=EpisodeMetadata(operator="lab"))
    assert cli.main(["replay", str(log)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert f"{log}: no simulator seed" in err and "dualres-sim record" in err
    seeded = write_log(tmp_path / "seeded.mcap")  # a seed, but no simulator configuration
    assert cli.main(["replay", str(seeded)]) == 1
    assert "'dualres.sim_config' metadata record" in capsys.readouterr().err


def test_dualres_sim_replay_takes_a_folder_and_names_what_it_cannot_find(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["replay", str(SAMPLE_LOGS), "-q"]) == 0
    assert "replayed 5 logs: pick 5/5" in capsys.readouterr().out
    assert cli.main(["replay", str(tmp_path / "nothing.mcap")]) == 2
    err = capsys.readouterr().err
    assert "nothing.mcap: no such file or directory" in err and "Traceback" not in err


def test_an_interrupted_replay_is_continued_by_running_it_again() -> None:
    parser = cli.build_parser()
    assert (
        continue_command("dualres-sim", ["replay", "logs/"], parser) == "dualres-sim replay logs/"
    )
    record = ["record", "-o", "eps", "--force"]
    assert continue_command("dualres-sim", record, parser).endswith("-o eps --resume")
    assert cli._kept(parser.parse_args(["replay", "logs/"])).startswith("the logs as they were")


def test_the_recorded_outcome_is_the_one_reached_by_the_last_logged_step() -> None:
    events = [TaskEvent(100, "pick_success"), TaskEvent(250, "success")]
    assert recorded_outcome(events, 300) == (True, True)  # a recording: hold steps after it
    assert recorded_outcome(events, 200) == (True, False)  # a rollout: it threads after its last
    assert recorded_outcome(events, 50) == (False, False)
