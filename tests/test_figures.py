"""The committed run's figures quoted in README.md, models/README.md and docs/results.md are the
ones its reports hold: each expected phrase is built from a report and looked up in the page
(line breaks read as spaces), so a figure typed by hand that drifts from its report fails here."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from dualres.data.stats import wilson_interval

REPO = Path(__file__).resolve().parents[1]
R4 = REPO / "models/proposed/eval/report.json"  # Algorithm 1, the predicted gaze
R3 = REPO / "models/proposed/eval_oracle/report.json"  # the oracle gaze
MORE = REPO / "experiments/reports/proposed_more_seeds/report.json"  # seeds 100020-100039
LADDER = REPO / "experiments/reports/ladder_r0_r1/report.json"  # R0, R1
STATE = REPO / "experiments/reports/privileged_state/report.json"  # R2
HELD_OUT = REPO / "experiments/reports/proposed_heldout/report.json"  # seeds 300000-300059
DAGGER_HELD_OUT = REPO / "models/proposed_dagger/eval/report.json"  # the same seeds
APPROACH_HELD_OUT = REPO / "models/proposed_dagger_approach/eval/report.json"  # the same seeds
SECOND_ROUND_HELD_OUT = REPO / "models/proposed_dagger_second_round/eval/report.json"  # the same
GAZE_REFINE_RUN = REPO / "models/proposed_dagger_gaze_refine"  # chosen on 200000-200159
GAZE_REFINE_HELD_OUT = GAZE_REFINE_RUN / "eval/report.json"  # seeds 310000-310059
GAZE_REFINE_TUNING = GAZE_REFINE_RUN / "eval_tuning/report.json"  # seeds 200000-200159
DAGGER_REPORTS = REPO / "experiments/reports/dagger_approach"
SECOND_ROUND_310000 = DAGGER_REPORTS / "second_round_heldout_310000.json"  # its base, the same
GAZE_REFINE_300000 = DAGGER_REPORTS / "second_round_gaze_refinement_retrained_heldout.json"
SECOND_ROUND_TUNING = DAGGER_REPORTS / "second_round_tuning_200000_200159.json"
GAZE_REFINE_320000 = DAGGER_REPORTS / "gaze_refine_heldout_320000.json"  # the second fresh set
SECOND_ROUND_320000 = DAGGER_REPORTS / "second_round_heldout_320000.json"  # its base, the same
LADDER_HELD_OUT_R0 = REPO / "experiments/reports/ladder_heldout/r0.json"  # the same seeds
LADDER_HELD_OUT_R3 = REPO / "experiments/reports/ladder_heldout/r3_second_round.json"  # the same


def _report(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def _page(name: str) -> str:
    """The page's text with every run of white space one space (figures wrap across lines)."""
    return re.sub(r"\s+", " ", (REPO / name).read_text())


def _count(report: dict[str, Any], key: str) -> tuple[int, int]:
    """(successes, trials) from the per-trial outcomes."""
    trials = report["per_trial"]
    return sum(t[f"{key}_success"] for t in trials), len(trials)


def _ci(successes: int, trials: int) -> str:
    lo, hi = wilson_interval(successes, trials)
    return f"{100 * lo:.0f}-{100 * hi:.0f} %"


def _rate(report: dict[str, Any], key: str) -> str:
    """``14/20 (48-85 %)``."""
    s, n = _count(report, key)
    return f"{s}/{n} ({_ci(s, n)})"


def _failures(report: dict[str, Any]) -> list[dict[str, Any]]:
    return [t for t in report["per_trial"] if not t["thread_success"]]


def _miss_offsets_mm(report: dict[str, Any]) -> list[float]:
    """|u| of each miss event: how far off the eye's axis the tip passed."""
    found = []
    for trial in _failures(report):
        for event in trial["events"]:
            m = re.search(r"u=(-?[\d.]+) mm", event.get("detail", ""))
            if event["kind"] == "miss" and m:
                found.append(abs(float(m.group(1))))
    return found


def test_reports_agree_with_their_own_totals() -> None:
    for path in (R4, R3, MORE, STATE):
        report = _report(path)
        for key in ("pick", "thread"):
            assert _count(report, key) == (report[key]["successes"], report["trials"]), path


def test_readme_quotes_the_committed_report() -> None:
    page, r4, more = _page("README.md"), _report(R4), _report(MORE)
    picks, n = _count(r4, "pick")
    threads, _ = _count(r4, "thread")
    assert picks == n, "the README says the run picks in all its trials"
    assert f"picks the thread in all {n} held-out trials and threads in {threads}" in page
    assert f"95 % intervals {_ci(picks, n)[:-2]} % and {_ci(threads, n)}" in page
    more_picks, m = _count(more, "pick")
    more_threads, _ = _count(more, "thread")
    total = f"on {n + m} held-out trials {picks + more_picks} picks and {threads + more_threads}"
    assert total in page
    assert f"{100 * (threads + more_threads) / (n + m):.0f} %" in page
    assert f"each of the {n - threads} trials that do not thread misses once" in page
    offsets = _miss_offsets_mm(r4)
    assert len(offsets) == n - threads  # one miss each
    assert all(t["recoveries_started"] == 0 for t in _failures(r4))  # and never tries again
    assert f"(the tip {min(offsets):.0f}-{max(offsets):.0f} mm beside the eye)" in page
    replay = _report(LADDER)["R1_replay"]["thread"]
    assert f"replayed demonstrations thread {replay['successes']}/{replay['trials']}" in page


def test_models_readme_quotes_the_committed_report() -> None:
    page, r4, r3 = _page("models/README.md"), _report(R4), _report(R3)
    picks, n = _count(r4, "pick")
    threads, _ = _count(r4, "thread")
    seeds = f"{r4['seeds'][0]}-{r4['seeds'][-1]}"
    assert (
        f"`dualres-eval models/proposed --trials {n} --max-steps {r4['max_steps']}` (held-out "
        f"seeds {seeds}" in page
    )
    assert f"pick {picks}/{n}, thread {threads}/{n} (`eval/report.json`)" in page
    oracle_picks, m = _count(r3, "pick")
    oracle_threads, _ = _count(r3, "thread")
    assert (
        f"pick {oracle_picks}/{m}, thread {oracle_threads}/{m} (`eval_oracle/report.json`)" in page
    )
    assert r4["max_steps"] == r3["max_steps"] and r4["seeds"] == r3["seeds"]


@pytest.mark.parametrize(
    "phrase",
    [
        lambda r4, r3, more: (
            f"| R4 | the committed run, Algorithm 1 | {_rate(r4, 'pick')} | {_rate(r4, 'thread')} |"
        ),
        lambda r4, r3, more: (
            f"| R3 | the committed run, fovea at the oracle gaze | {_rate(r3, 'pick')} | "
            f"{_rate(r3, 'thread')} |"
        ),
        lambda r4, r3, more: f"Both ran {r4['max_steps']} steps",
        lambda r4, r3, more: (
            "the policy took {fast} fast, {slow} slow and {recovery} recovery steps".format(
                **r4["steps_per_branch"]
            )
        ),
        lambda r4, r3, more: f"at {r4['control_steps_per_s']:.1f} control steps/s",
        lambda r4, r3, more: (
            f"it picks {_count(more, 'pick')[0]}/{more['trials']} and threads "
            f"{_count(more, 'thread')[0]}/{more['trials']}"
        ),
        lambda r4, r3, more: (
            f"{_count(r4, 'thread')[0] + _count(more, 'thread')[0]}/40 over the 40 seeds"
        ),
    ],
    ids=["R4", "R3", "steps", "branches", "rate", "more-seeds", "forty"],
)
def test_results_page_quotes_the_committed_reports(phrase: Any) -> None:
    page = _page("docs/results.md")
    r4, r3, more = _report(R4), _report(R3), _report(MORE)
    assert r4["trials"] + more["trials"] == 40
    assert phrase(r4, r3, more) in page


def _held_out_cells(report: dict[str, Any], bold_thread: bool) -> str:
    """A run's cells of the results page's first table: pick, thread, the after-miss counts."""
    from dualres.train.evaluate import TrialResult, after_miss

    a = after_miss([TrialResult(**t) for t in report["per_trial"]])
    s, n = _count(report, "thread")
    thread = f"**{s}/{n}** ({_ci(s, n)})" if bold_thread else _rate(report, "thread")
    return (
        f"| {_rate(report, 'pick')} | {thread} | {a['followed_by_recovery']} of {a['misses']} | "
        f"{a['of_which_threaded']} of {a['trials_missing_first_attempt']} |"
    )


def test_results_page_leads_with_the_fresh_held_out_reports() -> None:
    page = _page("docs/results.md")
    committed = _report(HELD_OUT)
    dagger, approach = _report(DAGGER_HELD_OUT), _report(APPROACH_HELD_OUT)
    second = _report(SECOND_ROUND_HELD_OUT)
    seeds = list(range(300000, 300060))
    assert committed["seeds"] == dagger["seeds"] == approach["seeds"] == second["seeds"] == seeds
    assert _held_out_cells(committed, bold_thread=False) in page
    assert _held_out_cells(dagger, bold_thread=False) in page
    assert _held_out_cells(approach, bold_thread=False) in page
    assert _held_out_cells(second, bold_thread=True) in page
    missed = approach["after_miss"]["trials_missing_first_attempt"]
    assert f"its first attempt misses in {missed} trials against" in page


def test_results_page_ladder_is_the_reports() -> None:
    page, ladder, state = _page("docs/results.md"), _report(LADDER), _report(STATE)

    def block(b: dict[str, Any]) -> str:
        return f"{b['successes']}/{b['trials']} ({_ci(b['successes'], b['trials'])})"

    for key in ("R0_with_misses", "R0_without_misses", "R1_replay"):
        assert f"| {block(ladder[key]['pick'])} | {block(ladder[key]['thread'])} |" in page
    assert f"| {_rate(state, 'pick')} | {_rate(state, 'thread')} |" in page


def test_results_page_ladder_on_the_fresh_held_out_seeds_is_the_reports() -> None:
    """The ladder's held-out columns: R0 from the recorder's summaries, R3 and R4 from the
    second DAgger round's reports on the same 60 seeds."""
    page = _page("docs/results.md")
    r0 = _report(LADDER_HELD_OUT_R0)
    r3, r4 = _report(LADDER_HELD_OUT_R3), _report(SECOND_ROUND_HELD_OUT)
    seeds = list(range(300000, 300060))
    assert r0["seeds"] == r3["seeds"] == r4["seeds"] == seeds
    assert r3["gaze"] == "oracle" and r4["gaze"] == "predicted"
    assert r3["run"] == "models/proposed_dagger_second_round"
    for key in ("R0_with_misses", "R0_without_misses"):
        rung = r0["rungs"][key]
        assert [e["seed"] for e in rung["episodes"]] == seeds
        rates = []
        for outcome in ("pick", "thread"):
            k = sum(e[f"{outcome}_success"] for e in rung["episodes"])
            assert rung[outcome]["successes"] == k
            rates.append(f"{k}/{len(seeds)} ({_ci(k, len(seeds))})")
        assert f"| {rates[0]} | {rates[1]} |" in page
    lines = (REPO / "docs/results.md").read_text().splitlines()
    for rung, report in (("R3", r3), ("R4", r4)):
        cells = f"| {_rate(report, 'pick')} | {_rate(report, 'thread')} |"
        assert cells in next(x for x in lines if x.startswith(f"| {rung} |"))
    started = r3["recoveries"]["started"], r4["recoveries"]["started"]
    assert f"θ starts {started[0]} recoveries at the oracle gaze against {started[1]}" in page
    both = sum(
        a["thread_success"] and b["thread_success"]
        for a, b in zip(r3["per_trial"], r4["per_trial"], strict=True)
    )
    assert f"({both} seeds under both)" in page
    missed = [r["after_miss"]["trials_missing_first_attempt"] for r in (r3, r4)]
    assert f"the first attempt misses in {missed[0]};" in page
    assert f"the first attempt misses in {missed[1]}." in page


def test_readme_and_models_readme_quote_the_dagger_runs_held_out_reports() -> None:
    second, approach = _report(SECOND_ROUND_HELD_OUT), _report(APPROACH_HELD_OUT)
    committed = _report(HELD_OUT)
    picks, n = _count(second, "pick")
    threads, _ = _count(second, "thread")
    readme = _page("README.md")
    assert f"picks {picks}/{n} and threads {threads}/{n} ({100 * threads / n:.0f} %" in readme
    assert f"`models/proposed`: {_count(committed, 'thread')[0]}/{n})" in readme
    models = _page("models/README.md")
    assert f"pick {picks}/{n}, thread {threads}/{n}" in models
    a_picks, a_threads = _count(approach, "pick")[0], _count(approach, "thread")[0]
    assert f"pick {a_picks}/{n}, thread {a_threads}/{n}" in models


def _pooled(reports: list[dict[str, Any]]) -> tuple[int, int, int, int, int, int]:
    """picks, threads, misses a recovery followed, misses, trials that missed first and
    threaded, trials that missed first, over several reports."""
    from dualres.train.evaluate import TrialResult, after_miss

    trials = [TrialResult(**t) for r in reports for t in r["per_trial"]]
    a = after_miss(trials)
    picks = sum(t.pick_success for t in trials)
    threads = sum(t.thread_success for t in trials)
    return (
        picks,
        threads,
        a["followed_by_recovery"],
        a["misses"],
        a["of_which_threaded"],
        a["trials_missing_first_attempt"],
    )


def test_results_page_leads_with_the_chosen_run_on_the_two_fresh_sets() -> None:
    """The gaze refinement run and its base on 310000-310059 and 320000-320059, both pooled,
    the same run on 300000-300059, and the tuning counts the choice was made on."""
    page = _page("docs/results.md")
    chosen = [_report(GAZE_REFINE_HELD_OUT), _report(GAZE_REFINE_320000)]
    base = [_report(SECOND_ROUND_310000), _report(SECOND_ROUND_320000)]
    earlier = _report(GAZE_REFINE_300000)
    for offset, a, b in zip((310000, 320000), chosen, base, strict=True):
        assert a["seeds"] == b["seeds"] == list(range(offset, offset + 60))
        assert _held_out_cells(a, bold_thread=True) in page
        assert _held_out_cells(b, bold_thread=False) in page
        for name in ("gaze_refine", "second_round"):
            run = f"models/proposed_dagger_{name}"
            assert (
                f"`dualres-eval {run} --trials 60 --seed-offset {offset} --max-steps 400`" in page
            )
    assert earlier["seeds"] == list(range(300000, 300060))
    assert chosen[0]["run"] == chosen[1]["run"] == earlier["run"]  # the same checkpoints
    assert _held_out_cells(earlier, bold_thread=False) in page
    p, t, rec, miss, later, first = _pooled(chosen)
    assert (
        f"pick {p}/120 ({_ci(p, 120)}), thread {t}/120 ({_ci(t, 120)}), a recovery after "
        f"{rec} of {miss} misses, {later} of the {first} trials that miss first threading later"
    ) in page
    assert 100 * p / 120 >= 95 and 100 * t / 120 >= 85 and 2 * rec >= miss and 3 * later >= first
    bp, bt, brec, bmiss, blater, bfirst = _pooled(base)
    assert f"its base {bp}/120, {bt}/120, {brec} of {bmiss}, {blater} of {bfirst}." in page
    tuned, base_tuned = _report(GAZE_REFINE_TUNING), _report(SECOND_ROUND_TUNING)
    assert tuned["seeds"] == base_tuned["seeds"] == list(range(200000, 200160))
    k = _count(tuned, "thread")[0], _count(base_tuned, "thread")[0]
    assert f"(tuning: {k[0]}/160 against {k[1]}/160;" in page
    failed = [x for r in [*chosen, earlier] for x in r["per_trial"] if not x["pick_success"]]
    assert f"Its {len(failed)} failed picks on the three held-out sets close the gripper" in page
    assert all(not any(e["kind"] == "grasp" for e in x["events"]) for x in failed)


def test_readme_and_models_readme_quote_the_gaze_refine_run() -> None:
    chosen, base = _report(GAZE_REFINE_HELD_OUT), _report(SECOND_ROUND_310000)
    earlier, tuned = _report(GAZE_REFINE_300000), _report(GAZE_REFINE_TUNING)
    p, t = _count(chosen, "pick")[0], _count(chosen, "thread")[0]
    readme = _page("README.md")
    assert f"picks {p}/60 and threads {t}/60 ({100 * t / 60:.0f} %)" in readme
    bp, bt = _count(base, "pick")[0], _count(base, "thread")[0]
    assert f"base there: {bp}/60, {bt}/60)" in readme
    ep, et = _count(earlier, "pick")[0], _count(earlier, "thread")[0]
    assert f"and {ep}/60, {et}/60 on the earlier set" in readme
    more, more_base = _report(GAZE_REFINE_320000), _report(SECOND_ROUND_320000)
    mp, mt = _count(more, "pick")[0], _count(more, "thread")[0]
    mbp, mbt = _count(more_base, "pick")[0], _count(more_base, "thread")[0]
    assert f"{mp}/60 and {mt}/60 on 60 more (320000-320059; its base: {mbp}/60, {mbt}/60)" in readme
    models = _page("models/README.md")
    assert (
        f"pick {p}/60, thread {t}/60 (the base run on the same seeds: {bp}/60, {bt}/60)" in models
    )
    assert f"it picks {ep}/60 and threads {et}/60" in models
    assert f"it picks {mp}/60 and threads {mt}/60 (the base run: {mbp}/60, {mbt}/60;" in models
    tp, tt = _count(tuned, "pick")[0], _count(tuned, "thread")[0]
    assert f"pick {tp}/160, thread {tt}/160" in models


def test_results_page_ladder_on_the_newer_fresh_seeds_is_the_reports() -> None:
    """R0-R4 on 310000-310059, R3 and R4 of the gaze refinement run, as the ladder's last
    sentence quotes them."""
    page = _page("docs/results.md")
    folder = REPO / "experiments/reports/ladder_heldout"
    r0, r1 = _report(folder / "r0_310000.json"), _report(folder / "r1_310000.json")
    r2, r3 = _report(folder / "r2_310000.json"), _report(folder / "r3_gaze_refine_310000.json")
    r4 = _report(GAZE_REFINE_HELD_OUT)
    seeds = list(range(310000, 310060))
    assert r0["seeds"] == r2["seeds"] == r3["seeds"] == r4["seeds"] == seeds
    assert [entry["seed"] for entry in r1["logs"]] == seeds
    assert r3["gaze"] == "oracle" and r4["gaze"] == "predicted"
    r0_rates = {
        f"{rung['pick']['successes']}/60 {rung['thread']['successes']}/60"
        for rung in r0["rungs"].values()
    }
    r1_rate = f"{r1['pick']['successes']}/60 {r1['thread']['successes']}/60"
    assert r0_rates == {r1_rate} == {"60/60 60/60"}
    assert "R0, R1 60/60;" in page
    failures = _failures(r2)
    first = [
        [e["kind"] for e in t["events"] if e["kind"] in ("miss", "success")][:1] for t in failures
    ]
    assert all(f == ["miss"] for f in first)
    assert f"R2 {_count(r2, 'thread')[0]}/60, each failure missing first;" in page
    picks, threads = _count(r3, "pick")[0], _count(r3, "thread")[0]
    assert picks == threads and r3["after_miss"]["misses"] == 0
    assert f"`models/proposed_dagger_gaze_refine` {picks}/60 picks, all threading;" in page
    assert (
        f"R4 {_count(r4, 'pick')[0]}/60, {_count(r4, 'thread')[0]}/60: the pick fails now." in page
    )
