"""The learning benchmark: its statistics against rliable, its tidy tables, the report from
result files, and the sweep as Hydra multiruns."""

from __future__ import annotations

import functools
import itertools
import json
import re
import signal
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
from omegaconf import OmegaConf
from rliable import library, metrics

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "learning"))

import report
import stats
import store
import suites
import sweep
import tidy

from torchrl_delay.training.config import validate
from torchrl_delay.training.run_lock import hold_run_lock

# --- statistics -----------------------------------------------------------------------------


def test_iqm_is_the_mean_of_the_middle_half_and_its_ci_is_rliables():
    scores = [9.0, 1.0, 4.0, 3.0, 100.0, 5.0, 6.0, 2.0]  # sorted: 1..6, 9, 100
    found = stats.interval(scores)
    assert found["iqm"] == pytest.approx((3 + 4 + 5 + 6) / 4)  # by hand: drop 2 each side
    assert found["iqm"] == pytest.approx(metrics.aggregate_iqm(np.array(scores)[:, None]))
    assert found["mean"] == pytest.approx(np.mean(scores))
    np.random.seed(stats.SEED)
    _, cis = library.get_interval_estimates(
        {"a": np.array(scores)[:, None]},
        lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)]),
        reps=stats.REPS)
    assert found["iqm_ci"] == pytest.approx(list(cis["a"][:, 0]))
    assert found["mean_ci"] == pytest.approx(list(cis["a"][:, 1]))
    assert found["iqm_ci"][0] < found["iqm"] < found["iqm_ci"][1]
    assert stats.interval([]) is None and stats.interval([3.0])["iqm_ci"] == [3.0, 3.0]


@pytest.mark.parametrize("seed", range(4))
def test_probability_of_improvement_is_rliables_ties_included(seed):
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 4, size=(5, 3)).astype(float)  # small integers: many ties
    y = rng.integers(0, 4, size=(3, 3)).astype(float)
    assert stats.probability_of_improvement(x, y) == pytest.approx(
        metrics.probability_of_improvement(x, y))
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)


def test_the_improvement_ci_is_the_one_rliable_bootstraps_with_its_own_metric():
    x, y = np.array([5.0, 7.0, 2.0, 9.0]), np.array([1.0, 3.0, 6.0])
    found = stats.improvement(x, y)
    np.random.seed(stats.SEED)
    points, cis = library.get_interval_estimates(
        {"p": (x[:, None], y[:, None])}, metrics.probability_of_improvement, reps=stats.REPS)
    assert found["p"] == pytest.approx(points["p"]) == pytest.approx(9 / 12)  # 9 of 12 pairs
    assert found["ci"] == pytest.approx(list(np.ravel(cis["p"])))
    assert found["n"] == [4, 3]


def test_a_comparison_carries_its_exact_p_value_and_its_family_gives_the_verdict():
    apart = stats.improvement([5, 6, 7, 8, 9], [0, 1, 2, 3, 4])
    assert apart["p"] == 1.0 and apart["p_value"] == pytest.approx(2 / 252)
    assert "verdict" not in apart  # a comparison alone is not decided
    (alone,) = stats.decide([apart])
    assert alone["verdict"] == stats.BETTER and alone["p_holm"] == pytest.approx(2 / 252)
    (reverse,) = stats.decide([stats.improvement([0, 1, 2, 3, 4], [5, 6, 7, 8, 9])])
    assert reverse["verdict"] == stats.WORSE
    # in a family of 7, Holm's smallest adjusted p-value is 7 x 2 / 252 = 0.056 > 0.05
    family = stats.decide([stats.improvement([5, 6, 7, 8, 9], [0, 1, 2, 3, 4])] * 7)
    assert {f["verdict"] for f in family} == {"not decided at 5 vs 5 runs"}
    assert family[0]["p_holm"] == pytest.approx(7 * 2 / 252) and family[0]["family_size"] == 7
    (three,) = stats.decide([stats.improvement([5, 6, 7], [1, 2, 3])])  # 2 / C(6, 3) = 0.1
    assert three["p_value"] == pytest.approx(0.1)
    assert three["verdict"] == stats.not_decided([3, 3]) == "not decided at 3 vs 3 runs"
    (same,) = stats.decide([stats.improvement([1, 5, 7], [1, 5, 7])])
    assert same["p"] == 0.5 and same["p_value"] == 1.0


def test_a_learning_curve_band_is_the_iqm_at_each_evaluation():
    values = np.array([[0.0, 10.0], [1.0, 20.0], [2.0, 30.0], [3.0, 40.0]])
    found = stats.curve(values)
    assert found["iqm"] == pytest.approx(list(scipy.stats.trim_mean(values, 0.25, axis=0)))
    assert all(lo <= m <= hi for lo, m, hi in zip(found["low"], found["iqm"], found["high"],
                                                   strict=True))


# --- result files and tidy tables -------------------------------------------------------------

def _record(algo: str, seed: int, curve: list[float], *, env: str = "InvertedPendulum-v5",
            delay: str = "uniform1-5", every: int = 5000, versions: dict | None = None,
            loss: str = "sac", wall: float = 100.0, queue: dict | None = None,
            episodes: int | None = None, config: dict | None = None) -> dict:
    evaluations = [{"frames": every * (i + 1), "mean": v, "returns": [v, v]}
                   for i, v in enumerate(curve)]
    total = every * len(curve)
    summary = {"seed": seed, "frames": total, "evaluations": evaluations, "wall_clock_s": wall,
               "max_delay": 5, "replay": {"excluded": total // 10}, "env": env,
               "final_eval_return": curve[-1], "finished": True}
    if episodes is not None:
        summary["episodes"] = episodes
    if versions is not None:
        summary["environment"] = {"cpu": "AMD EPYC", "versions": versions}
    record = {"experiment": "e", "summary": summary,
              "config": {"algo": {"name": algo, "loss": loss}, "env": {"id": env},
                         "delay": {"name": delay}, "total_frames": total, "eval_every": every,
                         "seed": seed, "git_commit": "abcdef0123", **(config or {})}}
    if queue is not None:
        record["queue"] = queue
    return record


ENV_NAMES = {"InvertedPendulum-v5": "inverted_pendulum", "HalfCheetah-v5": "half_cheetah"}


def _write(root: Path, record: dict, name: str | None = None) -> Path:
    """The record where the sweep exports it: runs/<algo>/<env name>/<delay>/seed<k>.json."""
    config = record["config"]
    path = root / "runs" / config["algo"]["name"] / ENV_NAMES[config["env"]["id"]] / \
        config["delay"]["name"] / (name or f"seed{config['seed']}.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record))
    return path


def test_a_run_row_holds_its_final_return_auc_and_early_return():
    record = _record("bpql", 0, [0.0, 100.0, 200.0, 200.0, 400.0, 600.0, 800.0, 900.0])
    run, rows = tidy.run_rows(record, "s", "f.json")
    assert run["final"] == 900.0
    assert run["final_window"] == 900.0  # at 40k, the last 10 % (above 36k) is the last one
    # trapezoid over 5k..40k: (50+150+200+300+500+700+850) * 5000 / 35000
    assert run["auc"] == pytest.approx((50 + 150 + 200 + 300 + 500 + 700 + 850) / 7)
    assert tidy.EARLY == (20_000, 40_000)
    assert run["early"] == pytest.approx((200 + 400 + 600 + 800 + 900) / 5)  # 20k .. 40k
    assert run["written"] == pytest.approx(0.9) and run["versions"] == "not recorded"
    assert [r["frames"] for r in rows] == list(range(5000, 40001, 5000))
    assert tidy.area_under_curve([5000, 10000, 15000], [0, 10, 30], until=10000) == 5.0
    assert np.isnan(tidy.early_return([5000, 10000], [1.0, 2.0]))


def test_the_windowed_final_return_is_the_mean_over_the_last_tenth_of_training():
    frames = list(range(5000, 100001, 5000))  # every 5k to 100k: the window holds 95k, 100k
    values = [float(f // 1000) for f in frames]
    assert Fraction(1, 10) == tidy.FINAL_WINDOW
    assert tidy.final_window_return(frames, values, 100_000) == pytest.approx((95 + 100) / 2)
    assert tidy.final_window_return(frames[:6], values[:6], 30_000) == 30.0  # 30k alone
    assert tidy.final_window_return([5000, 10000], [1.0, 2.0], 100_000) == 2.0  # the last
    assert np.isnan(tidy.final_window_return([], [], 100_000))
    run, _ = tidy.run_rows(_record("bpql", 0, values), "s", "f.json")
    assert run["final"] == 100.0 and run["final_window"] == pytest.approx(97.5)


VERSIONS = {"torch": "2.13.0+cpu", "torchrl": "0.15.0", "numpy": "2.4.6"}


def test_missing_evaluations_duplicated_seeds_and_mixed_versions_are_named(tmp_path):
    root = tmp_path / "results" / "s"
    for seed, final in enumerate([10.0, 20.0, 30.0]):
        _write(root, _record("sac", seed, [1.0, final], versions=VERSIONS))
    gap = _record("sac", 3, [1.0, 99.0], versions=VERSIONS)
    del gap["summary"]["evaluations"][0]  # the 5k evaluation is missing
    gapped = _write(root, gap)
    twin = _write(root, _record("sac", 0, [1.0, 1000.0], versions=VERSIONS), "again.json")
    other = _write(root, _record("sac", 4, [1.0, 40.0],
                                 versions={**VERSIONS, "torchrl": "0.16.0"}))
    resumed = _record("sac", 5, [1.0, 50.0], versions=VERSIONS)
    resumed["summary"]["code_history"] = [
        {"from_frames": 0, "git_commit": "a1", "environment": {"cpu": "x", "versions": VERSIONS}},
        {"from_frames": 5000, "git_commit": "a1", "environment": {"cpu": "y",
                                                                  "versions": VERSIONS}},
        {"from_frames": 7000, "git_commit": "b2", "environment": {"cpu": "y",
                                                                  "versions": VERSIONS}}]
    resumed = _write(root, resumed)
    runs, evaluations, problems = tidy.load({"s": root})
    named = {Path(name).name: p.what for p in problems for name in p.file.split(", ")}
    assert [p.what for p in problems if p.file == str(resumed)] == [
        "trained on other code part of the way (from 7000 frames: git_commit: a1 -> b2; "
        "whether the training code differs, this clone cannot tell): kept"]  # not the CPU's
    assert "missing at [5000]" in named[gapped.name] and "left out" in named[gapped.name]
    assert "seed 0 again, 2 files" in named[twin.name] and named["seed0.json"] == named[twin.name]
    assert "mixes versions" in named[other.name] and "torchrl 0.16.0" in named[other.name]
    assert sorted(runs["final"]) == [20.0, 30.0, 40.0, 50.0]  # not 99, nor either seed 0
    assert set(evaluations["file"]) == set(runs["file"])


def test_each_integrity_flag_names_its_files_by_kind(tmp_path):
    """A fixture of result files, one per flag: resumed before each stretch's commit was
    recorded, no record of a resume at all, no versions; and the files no flag fits."""
    root = tmp_path / "results" / "s"
    history = [{"from_frames": 0, "git_commit": "a1", "environment": {"versions": VERSIONS}}]
    fine = _record("sac", 0, [1.0, 2.0], versions=VERSIONS, queue={"started_at_frames": 0})
    recorded = _record("sac", 1, [1.0, 2.0], versions=VERSIONS,
                       queue={"started_at_frames": 5000})
    recorded["summary"]["code_history"] = history  # resumed, every stretch recorded
    resumed = _record("sac", 2, [1.0, 2.0], versions=VERSIONS,
                      queue={"started_at_frames": 5000})  # resumed with no code history
    unknown = _record("sac", 3, [1.0, 2.0], versions=VERSIONS)  # no queue, no history
    bare = _record("sac", 4, [1.0, 2.0], queue={"started_at_frames": 0})  # no versions
    late = _record("sac", 5, [1.0, 2.0], versions=VERSIONS)  # its history begins at 5000
    late["summary"]["code_history"] = [{**history[0], "from_frames": 5000}]
    paths = [_write(root, r) for r in (fine, recorded, resumed, unknown, bare, late)]
    runs, _, problems = tidy.load({"s": root})
    assert len(runs) == 6  # flagged files are kept
    kinds = {(Path(p.file).name, p.kind) for p in problems}
    assert kinds == {("seed2.json", tidy.FIRST_STRETCH_UNKNOWN),
                     ("seed3.json", tidy.FIRST_STRETCH_UNKNOWN),
                     ("seed5.json", tidy.FIRST_STRETCH_UNKNOWN),
                     ("seed4.json", tidy.VERSIONS_MISSING)}
    what = {Path(p.file).name: p.what for p in problems}
    assert what["seed2.json"].startswith("resumed with no code history of its first stretch")
    assert what["seed5.json"] == what["seed2.json"]
    assert what["seed3.json"].startswith("no code history and no sweep queue")
    grouped = report.flags(problems)
    assert [(g["kind"], g["files"]) for g in grouped] == [
        (tidy.FIRST_STRETCH_UNKNOWN, 3), (tidy.VERSIONS_MISSING, 1)]
    assert grouped[1]["entries"] == [{"files": str(paths[4]), "what": what["seed4.json"]}]
    folder = paths[0].parent.as_posix()
    assert report._files(folder, ["seed10", "seed2", "seed0"]) == f"{folder}/seed{{0,2,10}}.json"


def test_a_cell_of_runs_on_different_code_says_so_beside_its_numbers(
        tmp_path, quick_bootstrap, monkeypatch):
    """Two commits whose training code differs in one file; one seed of conservative-BPQL
    trained on the second."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
                              cwd=repo, check=True, capture_output=True,
                              text=True).stdout.strip()

    repo = tmp_path / "repo"
    repo.mkdir()
    git("init", "-q")
    commits = []
    for text in ("x = 1\n", "x = 2\n"):
        (repo / "torchrl_delay").mkdir(exist_ok=True)
        (repo / "torchrl_delay" / "a.py").write_text(text)
        git("add", "-A")
        git("commit", "-qm", text)
        commits.append(git("rev-parse", "HEAD"))
    monkeypatch.setattr(tidy, "code_spread", functools.partial(tidy.code_spread, repo=repo))
    suite, results = _fixture(tmp_path)
    for path in (results / "another_suite").rglob("*.json"):
        record = json.loads(path.read_text())
        moved = record["config"]["algo"]["name"] == "conservative_bpql" and \
            record["config"]["seed"] == 2
        record["config"]["git_commit"] = commits[1] if moved else commits[0]
        path.write_text(json.dumps(record))
    (table,) = report.build(suite, results, tmp_path / "out")["tables"]
    rows = {r["agent"]: r for r in table["rows"]}
    assert rows["conservative_bpql"]["code"]["commits"] == 2
    assert rows["conservative_bpql"]["code"]["files"] == 1
    assert rows["bpql"]["code"]["commits"] == 1
    assert table["code"]["commits"] == 2 and table["code"]["files"] == 1
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert f"- {report.label('conservative_bpql')}: the records name 2 commits, the training " \
           "code differing in 1 file between them; 3 runs name only their last stretch's\n" \
           in text
    assert f"- {report.label('bpql')}: the records name 1 commit; 3 runs name" in text
    # beside each verdict: the pair's commits
    versus = {(c["x"], c["y"]): c for c in table["comparisons"]}
    pair = versus[(report.label("conservative_bpql"), report.label("normal_sac"))]
    assert pair["auc"]["code"] == {"commits": 2, "files": 1, "unknown_first": 6}


def test_the_verdicts_say_where_a_decided_one_contradicts_the_papers_order(
        tmp_path, quick_bootstrap):
    """Normal SAC above conservative-BPQL in every run, where the paper's Table 1 has it far
    below (InvertedPendulum, Δmax 5: 32.2 against 958.8)."""
    suite, results = _fixture(tmp_path, seeds=5)
    for path in (results / "another_suite" / "runs" / "normal_sac").rglob("*.json"):
        record = json.loads(path.read_text())
        for e in record["summary"]["evaluations"]:
            e["mean"] += 5000.0
        path.write_text(json.dumps(record))
    found = report.build(suite, results, tmp_path / "out")
    (shown,) = [c for c in found["verdicts"]["shown"] if c["y"] == report.label("normal_sac")
                and c["measure"] == "AUC"]
    assert shown["verdict"] == stats.WORSE and shown["contradicts"]
    assert shown["paper"] == "X above (958.8 vs 32.2)"
    assert found["verdicts"]["worse"] == 2 and found["verdicts"]["better"] == 0
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert "| **worse** | X above (958.8 vs 32.2) · **contradicts** | the same |" in text
    assert text.index("## Verdicts") < text.index("## How to read the numbers")


@pytest.mark.parametrize("suite, said", [
    ("nosuch", "got 'nosuch'; allowed: cpu_scale (configs/benchmark/*.yaml with a report"),
    ("falls", "got 'falls', a suite file with no report section; allowed: cpu_scale"),
    ("EMPTY", "a suite file with no report section; allowed: cpu_scale")])
def test_a_suite_the_report_cannot_read_is_refused_in_one_line(suite, said, tmp_path,
                                                                monkeypatch, capsys):
    if suite == "EMPTY":
        suite = str(tmp_path / "empty.yaml")
        Path(suite).write_text("")
    monkeypatch.setattr(sys, "argv", ["report.py", "--render", "--suite", suite])
    with pytest.raises(SystemExit) as stop:
        report.main()
    assert stop.value.code == 2
    (line,) = [x for x in capsys.readouterr().err.splitlines() if "error" in x]
    assert said in line


@pytest.mark.parametrize("args, said", [
    (["--results", "NOSUCH"], "--results: got '{tmp}/NOSUCH', not a folder; allowed: a folder"),
    (["--results", ""], "--results: got an empty path; allowed: a folder"),
    (["--output", "FILE"], "--output: got '{tmp}/FILE', a file or a path under one; allowed"),
    (["--output", "FILE/under"], "--output: got '{tmp}/FILE/under', a file or a path under one"),
    (["--render", "--output", "."], "--render: {tmp}/BENCHMARKS.json cannot be rendered "
                                    "(FileNotFoundError); allowed: an --output folder"),
    (["--render", "--output", "EMPTY_JSON"], "--render: {tmp}/json/BENCHMARKS.json cannot be "
                                             "rendered (UndefinedError)"),
    (["--suite", "NOSUCH.yaml"], "--suite: got '{tmp}/NOSUCH.yaml', no such file; allowed: "),
    (["--suite", "BAD.yaml"], "--suite: got '{tmp}/BAD.yaml', not readable as YAML")])
def test_a_bad_results_or_output_folder_is_refused_in_one_line(args, said, tmp_path,
                                                                monkeypatch, capsys):
    (tmp_path / "FILE").write_text("")
    (tmp_path / "BAD.yaml").write_text("report: [")
    (tmp_path / "json").mkdir()
    (tmp_path / "json" / "BENCHMARKS.json").write_text("{}")
    paths = {"EMPTY_JSON": tmp_path / "json"}
    args = [a if a.startswith("--") or a == "" else str(paths.get(a, tmp_path / a))
            for a in args]
    monkeypatch.setattr(sys, "argv", ["report.py", *args])
    with pytest.raises(SystemExit) as stop:
        report.main()
    assert stop.value.code == 2
    (line,) = [x for x in capsys.readouterr().err.splitlines() if "error" in x]
    assert said.format(tmp=tmp_path) in line


def test_a_report_section_without_its_tables_is_refused_before_any_result_is_read(tmp_path):
    suite = tmp_path / "s.yaml"
    suite.write_text("blocks:\n  - [bench_reference_inverted_pendulum]\nreport:\n"
                     "  comparisons: []\n")
    with pytest.raises(suites.SuiteError,
                       match=r"report.tables: got None; allowed: a non-empty list"):
        report.build(suite, tmp_path / "results", tmp_path / "out")


def test_a_cell_whose_runs_are_a_superseded_variants_says_so_beside_its_table(
        tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path)
    suite.write_text(SUITE + """  superseded:
    - root: old
      reason: an earlier target
      kept: [{agent: normal_sac, env: InvertedPendulum-v5}]
""")
    for seed in range(2):  # the superseded variant's own runs, under their root
        _write(results / "old", _record("normal_sac", seed, [1.0, 2.0, 3.0, 4.0]))
    found = report.build(suite, results, tmp_path / "out")
    rows = {r["agent"]: r for r in found["tables"][0]["rows"]}
    assert rows["normal_sac"]["superseded"] and not rows["conservative_bpql"]["superseded"]
    (superseded,) = found["superseded"]
    assert superseded["rows"][0]["seeds"] == "2 / 3"
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert f"{report.label('normal_sac')}: the runs of a superseded variant" in text


def test_a_fixed_temperature_is_named_beside_the_learner_choices_it_departs_from():
    table4 = report.LEARNER_CHOICES["Table 4's"]
    assert "fixed_alpha=False" in table4
    assert report.learner_choices_label(table4) == "Table 4's"
    assert report.learner_choices_label(table4.replace("fixed_alpha=False", "fixed_alpha=True")) \
        == "Table 4's but α fixed at 0.2 (no temperature loss)"
    other = table4.replace("init=default", "init=orthogonal")
    assert report.learner_choices_label(other) == other


def test_the_speed_page_holds_every_speed_result_and_the_report_every_other(tmp_path):
    report.write_speed(tmp_path)
    speed = (tmp_path / "docs" / "speed.md").read_text()
    others = report.result_tables(tmp_path, speed=False)
    for path in sorted((store.REPO / "benchmarks" / "results").glob("*.md")):
        shown = f"`{path.relative_to(store.REPO)}`" in speed
        assert shown == (path.stem in report.SPEED_RESULTS), path.name
        assert (path.stem in others) != shown
    assert "do not edit by hand" in speed


def test_a_change_of_commit_says_whether_the_training_code_differs(tmp_path):
    """A git repository of three commits: the second changes a suite file only (the same
    training code), the third a module of the package."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
                              cwd=tmp_path, check=True, capture_output=True,
                              text=True).stdout.strip()

    git("init", "-q")
    commits = []
    for path, text in [("torchrl_delay/a.py", "x = 1\n"), ("configs/benchmark/s.yaml", "b\n"),
                       ("torchrl_delay/a.py", "x = 2\n")]:
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)
        git("add", "-A")
        git("commit", "-qm", path)
        commits.append(git("rev-parse", "HEAD"))
    history = [{"from_frames": f, "git_commit": c, "environment": {"versions": VERSIONS}}
               for f, c in zip((0, 5000, 9000), commits, strict=True)]
    assert tidy._code_changes(history, tmp_path) == [
        f"from 5000 frames: git_commit: {commits[0]} -> {commits[1]}; the training code "
        "(torchrl_delay/, recipes/, configs/ less its suite files) is the same at both",
        f"from 9000 frames: git_commit: {commits[1]} -> {commits[2]}; the training code "
        "differs in 1 file(s): torchrl_delay/a.py"]
    assert tidy.training_code_diff(commits[0], "f" * 40, tmp_path) is None  # not in history


# --- the report -------------------------------------------------------------------------------

SUITE = """
blocks:
  - [{experiment: bench_reference_inverted_pendulum, only: {seed: [0]}}]
report:
  seeds: 3
  comparisons: [[conservative_bpql, each], [bpql, conservative_bpql]]
  tables:
    - title: "a small table"
      slug: small
      env: InvertedPendulum-v5
      frames: 20000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, bpql, normal_sac]
      experiments: [bench_table1_inverted_pendulum]
"""


def _fixture(tmp_path: Path, seeds: int = 3) -> tuple[Path, Path]:
    suite = tmp_path / "another_suite.yaml"
    suite.write_text(SUITE)
    results = tmp_path / "results"
    root = results / "another_suite"
    curves = {"random": [5.0, 5.0, 4.0, 6.0], "sac": [10.0, 300.0, 600.0, 1000.0],
              "conservative_bpql": [10.0, 200.0, 500.0, 900.0],
              "normal_sac": [8.0, 10.0, 12.0, 14.0]}
    curves["bpql"] = curves["conservative_bpql"]
    for algo, curve in curves.items():
        for seed in range(seeds):
            record = _record(algo, seed, [v + 10 * seed for v in curve],
                             delay="none" if algo in ("random", "sac") else "uniform1-5",
                             loss="none" if algo == "random" else "sac")
            _write(root, record)
    return suite, results


@pytest.fixture
def quick_bootstrap(monkeypatch):
    monkeypatch.setattr(stats, "REPS", 300)
    monkeypatch.setattr(stats, "CURVE_REPS", 100)


def test_the_report_computes_its_numbers_from_result_files_and_links_its_figures(
        tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path)
    out = tmp_path / "out"
    found = report.build(suite, results, out)
    assert found == json.loads((out / "BENCHMARKS.json").read_text())
    (table,) = found["tables"]
    rows = {row["agent"]: row for row in table["rows"]}
    finals = [900.0, 910.0, 920.0]
    assert rows["conservative_bpql"]["final"]["iqm"] == pytest.approx(
        scipy.stats.trim_mean(finals, 0.25))
    assert rows["conservative_bpql"]["seeds"] == [0, 1, 2]
    low, high = np.mean([6.0, 16.0, 26.0]), np.mean([1000.0, 1010.0, 1020.0])
    assert rows["conservative_bpql"]["normalized_final"]["mean"] == pytest.approx(
        (np.mean(finals) - low) / (high - low))
    assert rows["sac"]["paper_final"] == 964.3
    versus = {(c["x"], c["y"]): c for c in table["comparisons"]}
    normal = versus[(report.label("conservative_bpql"), report.label("normal_sac"))]
    # every run above: P = 1, exact p 2 / C(6, 3) = 0.1, and Holm over the table's 2 (BPQL
    # against conservative-BPQL is listed on its own, and not counted again among "each")
    assert normal["final_window"]["p"] == 1.0
    assert normal["final_window"]["p_value"] == pytest.approx(0.1)
    assert normal["final_window"]["p_holm"] == pytest.approx(0.2)
    assert normal["final_window"]["verdict"] == "not decided at 3 vs 3 runs"
    same = versus[(report.label("bpql"), report.label("conservative_bpql"))]
    assert same["final_window"]["p"] == 0.5 and same["final_window"]["p_value"] == 1.0
    assert [(f["where"], f["measure"], f["size"]) for f in table["families"]] == [
        ("a small table", "final return (last 10 %)", 2), ("a small table", "AUC", 2)]
    assert found["families"] == table["families"]
    assert found["smallest_p"] == [{"runs": [3, 3], "p": pytest.approx(0.1),
                                    "largest_family": 0}]
    assert table["identity"] == {"shared": 3, "identical": 3, "differ": [], "apart": [],
                                 "simulated": []}
    assert found["remaining"]["experiments"] == []  # the suite's two runs have result files
    (results / "another_suite" / "runs" / "sac" / "inverted_pendulum" / "none" /
     "seed0.json").unlink()
    (left,) = report.remaining_section(suite, results)["experiments"]
    assert left["name"] == "bench_reference_inverted_pendulum seed=0" and left["runs"] == 1
    text = (out / "BENCHMARKS.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links and all((out / link).is_file() for link in links), links
    learning = [link for link in links if "results/learning" in link or "plots" in link]
    assert len(learning) == 2 and all("another_suite/plots" in link for link in learning)
    assert "P(X > Y)" in text
    assert "1.00 [1.00, 1.00], Holm p 0.200, not decided at 3 vs 3 runs" in text
    assert "| 3 vs 3 | 0.100 | none: no verdict is possible |" in text


def test_at_five_runs_a_side_a_table_decides_its_comparisons(tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path, seeds=5)
    (table,) = report.build(suite, results, tmp_path / "out")["tables"]
    versus = {(c["x"], c["y"]): c for c in table["comparisons"]}
    normal = versus[(report.label("conservative_bpql"), report.label("normal_sac"))]
    # exact p 2 / 252 (every run above), Holm over the table's 2: 2 x 2 / 252 = 0.016
    assert normal["final_window"]["p_holm"] == pytest.approx(2 * 2 / 252)
    assert normal["final_window"]["verdict"] == normal["auc"]["verdict"] == stats.BETTER
    same = versus[(report.label("bpql"), report.label("conservative_bpql"))]
    assert same["auc"]["verdict"] == "not decided at 5 vs 5 runs"
    assert [f["better"] for f in table["families"]] == [1, 1]
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert "1.00 [1.00, 1.00], Holm p 0.016, better" in text
    assert "| 5 vs 5 | 0.0079 | 6 |" in text


def test_the_papers_delay_free_rows_are_quoted_at_every_max_delay():
    """Table 1 prints random policy and delay-free SAC once, above its Δmax rows."""
    agents = ["random", "sac", "conservative_bpql", "dcac_rlrd", "conservative_sac"]
    at_5 = report.paper_figures("Walker2d-v5", 5, agents)
    at_10 = report.paper_figures("Walker2d-v5", 10, agents)
    assert at_5["sac"] == at_10["sac"] == [3305.5, None]
    assert at_5["random"] == at_10["random"] == [1.9, None]
    assert at_5["conservative_bpql"] == [2843.2, 0.85]
    assert at_10["conservative_bpql"] == [2122.3, 0.64]
    assert at_10["dcac_rlrd"] == [1492.5, None]  # quoted as DC/AC's
    assert at_10["conservative_sac"] == [None, None]  # not in the paper
    assert report.paper_figures("Ant-v5", 5, ["sac"]) == {"sac": [None, None]}


def test_a_flawed_result_file_is_named_in_the_report(tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path)
    flawed = _record("normal_sac", 5, [1.0, 2.0, 3.0, 4.0])
    flawed["summary"]["evaluations"].pop(1)
    path = _write(results / "another_suite", flawed)
    report.build(suite, results, tmp_path / "out")
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert "## Result files left out or flagged" in text
    assert f"`{path}`" in text
    assert "evaluations missing at [10000]" in text


def _anchor(path: Path, curves: dict[int, list[float]], episodes: int | None = None) -> Path:
    """An anchors file: one curve per seed, evaluated every 5k; ``episodes`` a run's
    episode count at each evaluation where given."""
    path.write_text(json.dumps({"what": "their code", "command": "python main.py", "runs": [
        {"seed": seed, "evaluations": [{"frames": 5000 * (i + 1), "mean": v,
                                        **({"episodes": episodes * (i + 1)} if episodes
                                           else {})}
                                       for i, v in enumerate(curve)]}
        for seed, curve in curves.items()]}))
    return path


AUTHORS = """  authors:
    - {{env: HalfCheetah-v5, max_delay: 5, suite: early, agent: conservative_bpql,
       delay: uniform1-5, frames: 40000, measures: [early, auc], anchors: [{cheetah}]}}
    - {{env: InvertedPendulum-v5, max_delay: 5, suite: falls, agent: conservative_bpql,
       delay: uniform1-5, frames: 60000, measures: [early, auc, final_window],
       anchors: [{pendulum}]}}
"""


def test_the_authors_code_is_set_beside_ours_task_by_task(tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path)
    their = {3: [0, 0, 0, 100, 100, 100, 100, 100, 500], 4: [0, 0, 0, 200, 200, 200, 200, 200]}
    cheetah = _anchor(tmp_path / "cheetah.json", their)
    # on the pendulum: seed 1 ran the whole 60k, seed 2 stopped at 40k, seed 3 at 30k
    pendulum = _anchor(tmp_path / "pendulum.json", {
        1: [0.0] * 3 + [50.0] * 9, 2: [0.0] * 3 + [70.0] * 5, 3: [0.0] * 6}, episodes=25)
    suite.write_text(SUITE + AUTHORS.format(cheetah=cheetah, pendulum=pendulum))
    for seed in range(3):  # 12 evaluations to 60k: 300 + seed from 20k on
        curve = [0.0] * 3 + [300.0 + seed] * 9
        _write(results / "early", _record("conservative_bpql", seed, curve,
                                          env="HalfCheetah-v5"))
        _write(results / "falls", _record("conservative_bpql", seed, curve))
    found = report.build(suite, results, tmp_path / "out")
    cheetah_task, pendulum_task = found["authors"]["tasks"]
    assert cheetah_task["ours"]["early"]["iqm"] == pytest.approx(301.0)
    assert cheetah_task["theirs"]["early"]["mean"] == pytest.approx(150.0)
    # AUC to 40k: zeros to 15k, a ramp to 20k, then flat: (2.5 k + 20 k) x level / 35 k
    assert cheetah_task["theirs"]["auc"]["mean"] == pytest.approx(150.0 * 22.5 / 35)
    assert cheetah_task["ours"]["auc"]["iqm"] == pytest.approx(301.0 * 22.5 / 35)
    assert set(cheetah_task["improvement"]) == {"early", "auc"}
    # the early return reads the runs that reached 40k (seeds 1 and 2), the AUC and final
    # return the one that reached 60k (seed 1)
    assert pendulum_task["theirs"]["early"]["n"] == 2
    assert pendulum_task["theirs"]["early"]["mean"] == pytest.approx(60.0)
    assert pendulum_task["theirs"]["auc"]["n"] == pendulum_task["theirs"]["final_window"]["n"] == 1
    assert pendulum_task["theirs"]["final_window"]["mean"] == 50.0
    assert pendulum_task["theirs_reached"] == {"1": 60000, "2": 40000, "3": 30000}  # JSON
    assert pendulum_task["extra_steps"] == pytest.approx(5 * 25 * 8 / 40000)
    assert cheetah_task["extra_steps"] is None  # no episode counts in its anchors
    early = cheetah_task["improvement"]["early"]
    assert early["p"] == 1.0 and early["n"] == [3, 2]
    assert early["p_value"] == pytest.approx(0.2)  # 2 / C(5, 2)
    # each measure is one family over the tasks: Holm over the 2 early returns
    families = {f["measure"]: f for f in found["families"]
                if f["where"] == report.SECTIONS["authors"]}
    assert families["early return"]["size"] == 2 and families["AUC"]["size"] == 2
    assert families[report.MEASURES["final_window"]]["size"] == 1
    assert early["p_holm"] == pytest.approx(0.4)
    assert early["verdict"] == "not decided at 3 vs 2 runs"
    shown = [c for c in found["verdicts"]["shown"] if c["where"] == report.SECTIONS["authors"]]
    assert len(shown) == 5  # every comparison with the authors' code, decided or not
    assert {c["task"] for c in shown} == {"HalfCheetah-v5, Δ 5", "InvertedPendulum-v5, Δ 5"}
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert text.index("## Verdicts") < text.index("## Against the authors' BPQL code") < \
        text.index("## How to read the numbers")
    assert "in the early return only:\nseed 2 at 40k." in text
    assert "in no measure:\nseed 3 at 30k." in text
    assert "Their command: `python main.py`." in text
    # the AUC at 3 vs 1: the bootstrap cannot resample their one run
    assert "1.00 (one run on a side: no interval), Holm p" in text
    assert "1.00 [1.00, 1.00], Holm p 0.400, not decided at 3 vs 2 runs" in text
    _anchor(tmp_path / "again.json", {1: [0.0] * 12})
    suite.write_text(SUITE + AUTHORS.format(cheetah=cheetah, pendulum=f"{pendulum}, "
                                            f"{tmp_path / 'again.json'}"))
    with pytest.raises(suites.SuiteError, match=r"seed\(s\) \[1\] in more than one anchors"):
        report.build(suite, results, tmp_path / "out")
    suite.write_text(SUITE + AUTHORS.format(cheetah=tmp_path / "nosuch.json", pendulum=pendulum))
    with pytest.raises(suites.SuiteError, match=r"anchors file\(s\) .*nosuch.json.* do not exist"):
        report.build(suite, results, tmp_path / "out")


APART = """  apart:
    title: "one change at a time"
    env: InvertedPendulum-v5
    max_delay: 5
    delay: uniform1-5
    frames: 20000
    measures: [auc, final_window]
    cells:
      bpql: {suite: dcac_defaults, agent: conservative_bpql, label: "the defaults"}
      dcac: {suite: dcac_defaults, agent: dcac, label: "the defaults"}
      dcac_own: {suite: another_suite, agent: dcac, label: "its own"}
      %s
    comparisons: [[bpql, dcac], [dcac, dcac_own]%s]
"""
DEFAULTS = {"init": "orthogonal", "alpha_init": 1.0, "temperature_loss": "alpha",
            "update_order": "sequential", "fixed_alpha": False}
DCAC_OWN = {"init": "default", "alpha_init": 0.2, "temperature_loss": "log_alpha",
            "update_order": "joint", "fixed_alpha": True}


def test_each_comparison_apart_says_whether_the_algorithm_or_the_choices_differ(
        tmp_path, quick_bootstrap, monkeypatch):
    suite, results = _fixture(tmp_path)
    remaining = report.remaining_section

    def two_vdpo_runs_left(suite_file, results_root):  # as if its suite had them to make
        found = remaining(suite_file, results_root)
        if found["suite"] == "dcac_defaults":
            found["cells"] += [("vdpo", "InvertedPendulum-v5", "uniform1-5", 20000)] * 2
        return found

    monkeypatch.setattr(report, "remaining_section", two_vdpo_runs_left)
    suite.write_text(SUITE + APART % ("later: {suite: dcac_defaults, agent: vdpo, label: later}",
                                      ""))
    for seed in range(5):
        for root, algo, curve, config in (
                ("dcac_defaults", "conservative_bpql", [100.0, 200.0, 300.0, 400.0], DEFAULTS),
                ("dcac_defaults", "dcac", [10.0, 20.0, 30.0, 40.0], DEFAULTS),
                ("another_suite", "dcac", [10.0, 20.0, 30.0, 40.0], DCAC_OWN)):
            shift = seed if root == "dcac_defaults" else seed + 0.5  # interleaved seeds
            _write(results / root, _record(algo, seed, [v + shift for v in curve],
                                           config=config))
    found = report.build(suite, results, tmp_path / "out")
    apart = found["apart"]
    rows = {r["name"]: r for r in apart["rows"]}
    assert rows["DC/AC, its own"]["choices"] == (
        "Table 4's but α fixed at 0.2 (no temperature loss): PyTorch's default "
        "initialisation, α fixed at 0.2, one summed optimiser step")
    assert rows["DC/AC, the defaults"]["choices"] == (
        "the library's defaults: orthogonal initialisation, zero biases, α learned from "
        "α₀ = 1.0 by the -α (log π + H̄) loss, a critic step, then the actor and α")
    algorithm, choices = apart["comparisons"]
    assert algorithm["differs"] == "the algorithm"
    assert choices["differs"] == "the learner choices"
    # every run above: exact p 2 / C(10, 5), Holm over the family's two comparisons
    assert algorithm["auc"]["p_value"] == pytest.approx(2 / 252)
    assert algorithm["auc"]["p_holm"] == pytest.approx(4 / 252)
    assert algorithm["auc"]["verdict"] == stats.BETTER and algorithm["auc"]["choices"] is None
    assert choices["auc"]["verdict"] == "not decided at 5 vs 5 runs"
    assert choices["auc"]["choices"] == f"X: {rows['DC/AC, the defaults']['choices']}; " \
                                        f"Y: {rows['DC/AC, its own']['choices']}"
    assert [(f["where"], f["size"]) for f in apart["families"]] == [
        ("one change at a time", 2)] * 2
    assert all(f in found["families"] for f in apart["families"])  # and in the report's list
    # the paper's Table 1 order of two algorithms, none between one algorithm's two cells
    paper = report.paper_figures("InvertedPendulum-v5", 5, ["conservative_bpql", "dcac"])
    assert algorithm["auc"]["paper"] == report.paper_order(paper["conservative_bpql"][0],
                                                           paper["dcac"][0]) is not None
    assert choices["auc"]["paper"] is None
    shown = {(c["x"], c["y"], c["measure"]) for c in found["verdicts"]["shown"]}
    assert ("conservative-BPQL (random), the defaults", "DC/AC, the defaults", "AUC") in shown
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    section = text[text.index("## one change at a time"):].split("\n## ")[0]
    table = [line for line in section.splitlines() if line.startswith("| X | Y |")
             or line.startswith("| DC/AC, the defaults | DC/AC, its own")]
    assert table == ["| X | Y | differs | P(X > Y), AUC | P(X > Y), final return (last 10 %) |",
                     f"| DC/AC, the defaults | DC/AC, its own | the learner choices | "
                     f"{report._pi(choices['auc'])} | {report._pi(choices['final_window'])} |"]
    assert "\n|---|---|---|---|---|\n| conservative-BPQL" in section
    # a cell whose suite has runs of it left: said, with how many
    assert apart["missing"] == [{"cell": "VDPO (constant Δmax), later", "suite": "dcac_defaults",
                                 "runs_left": 2}]
    assert "No runs yet: VDPO (constant Δmax), later (the `dcac_defaults` suite, 2 runs " \
           "left).\nSee" in section
    assert (tmp_path / "out" / apart["figure"]).is_file()
    # a cell that no run of its suite makes, where the suite has no run left: refused, and
    # nothing written
    suite.write_text(SUITE + APART % ("typo: {suite: another_suite, agent: dcca, label: x}", ""))
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(suites.SuiteError, match=r"^report.apart.cells.typo: no result file of "
                       r"the another_suite suite is dcca on InvertedPendulum-v5.*none of its "
                       r"runs left makes one"):
        report.build(suite, results, tmp_path / "out")
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()
            and p != suite} == {p: t for p, t in before.items() if p != suite}
    # a Δmax other than the one the cells' runs record: refused, naming it
    suite.write_text(SUITE + (APART % ("", "")).replace("max_delay: 5", "max_delay: 10"))
    with pytest.raises(suites.SuiteError, match=r"^report.apart.max_delay: got 10, but the runs "
                       r"of cell bpql record Δmax \[5\]; allowed: 5$"):
        report.build(suite, results, tmp_path / "out")


def test_the_runs_a_suite_has_left_name_their_cells(tmp_path):
    """Each run left is (agent, env, delay, frames), so that a cell's own count is known."""
    (tmp_path / "dcac_defaults").mkdir()
    found = report.remaining_section("dcac_defaults", tmp_path)
    assert found["cells"] == [("dcac", "Hopper-v5", "uniform1-5", 100_000)] * 5
    variants = report.remaining_section("sample_efficiency", tmp_path)["cells"]
    assert ("bpql:orthogonal", "HalfCheetah-v5", "constant5", 60_000) in variants


def _apart_spec(change: str = "", pairs: str = "") -> dict:
    return OmegaConf.to_container(OmegaConf.create(
        "apart:\n" + (APART % (change, pairs)).split("apart:\n", 1)[1]))["apart"]


@pytest.mark.parametrize(("spec", "said"), [
    ([], r"report.apart: got \[\]; allowed: a mapping with title"),
    ({**_apart_spec(), "colour": "red"}, r"report.apart: got \[.*'colour'.*\]; allowed: exactly"),
    ({**_apart_spec(), "max_delay": "five"}, r"report.apart.max_delay: got 'five'; allowed: a "
                                             r"positive integer"),
    ({**_apart_spec(), "measures": "auc"}, r"report.apart.measures: got 'auc'; allowed: a list"),
    ({**_apart_spec(), "measures": None}, r"report.apart.measures: got None"),
    ({**_apart_spec(), "measures": ["auc", "last"]}, r"measures: got \['auc', 'last'\]; allowed:"
                                                     r" a list of distinct measures among early"),
    ({**_apart_spec(), "cells": [1, 2]}, r"report.apart.cells: got \[1, 2\]; allowed: a mapping"),
    (_apart_spec("x: {suite: 5, agent: dcac, label: x}"),
     r"report.apart.cells.x: got \{'suite': 5.*\}; allowed: a mapping of suite, agent, label"),
    (_apart_spec("x: {suite: falls, agent: dcac, label: x, seeds: [0]}"),
     r"report.apart.cells.x: got"),
    (_apart_spec("x: {suite: nosuch, agent: dcac, label: x}"),
     r"report.apart.cells.x.suite: got 'nosuch'; allowed: .*falls.* or another_suite$"),
    (_apart_spec(pairs=", [dcac, dcac]"), r"comparisons: got \['dcac', 'dcac'\]; allowed: a pair"),
    ({**_apart_spec(), "measures": [["auc"]]}, r"report.apart.measures: got \[\['auc'\]\]"),
    ({**_apart_spec(), "title": ""}, r"report.apart.title: got ''; allowed: a non-empty string"),
    ({**_apart_spec(), "cells": {5: {}, "b": {}}}, r"report.apart.cells: got .*each name a str"),
    (_apart_spec("x: {suite: falls, agent: dcac, label: 'a | b'}"),
     r"report.apart.cells.x: got .*without '\|' or line breaks$"),
    (_apart_spec("x: {suite: dcac_defaults, agent: dcac, label: again}"),
     r"report.apart.cells.x: got .*; allowed: a cell other than dcac's \(the same suite and "
     r"agent\)$"),
    (_apart_spec(pairs=", [dcac_own, dcac]"), r"comparisons: got \['dcac_own', 'dcac'\]; allowed:"
                                              r" .*each pair once in either order$"),
    (_apart_spec(pairs=", [bpql, dcac, dcac_own]"), r"comparisons: got \['bpql', 'dcac', "
                                                    r"'dcac_own'\]; allowed: a pair \[X, Y\]"),
    (_apart_spec(pairs=", [dcac, nosuch]"), r"comparisons: got \['dcac', 'nosuch'\]; allowed: a "
                                            r"pair \[X, Y\] of two distinct cells of bpql, dcac,"),
])
def test_a_bad_apart_section_is_refused_in_one_line_naming_its_key(spec, said):
    with pytest.raises(suites.SuiteError, match=said):
        report.check_apart_spec(spec, "another_suite")


def test_a_table_reads_its_references_from_the_suite_it_names(tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path)
    suite.write_text(SUITE + """    - title: "a plug-in beside ours"
      slug: plugin
      suite: plugin_td3_bpql
      references: another_suite
      env: InvertedPendulum-v5
      frames: 20000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, td3]
      experiments: [bench_plugin]
""")
    plugin = results / "plugin_td3_bpql"
    for seed in range(3):  # the plug-in suite's own conservative-BPQL cell, not Table 1's
        _write(plugin, _record("conservative_bpql", seed, [1.0, 2.0, 3.0, 500.0]))
        _write(plugin, _record("td3", seed, [1.0, 2.0, 3.0, 100.0 * seed],
                               config={"init": "orthogonal"}))
        _write(plugin, _record("sac", seed, [1.0, 2.0, 3.0, 5000.0],
                               delay="none"))  # not the named references
    (first_table, table) = report.build(suite, results, tmp_path / "out")["tables"]
    rows = {row["agent"]: row for row in table["rows"]}
    assert rows["sac"]["seeds"] == rows["random"]["seeds"] == [0, 1, 2]
    assert rows["conservative_bpql"]["final"]["iqm"] == 500.0  # its own suite's, not Table 1's
    low, high = np.mean([6.0, 16.0, 26.0]), np.mean([1000.0, 1010.0, 1020.0])
    assert rows["td3"]["normalized_final"]["mean"] == pytest.approx(
        (100.0 - low) / (high - low))
    assert table["missing"] == [] and table["references"] == "another_suite"
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert "the\n`another_suite` suite's runs" in text
    assert table["references_choices"].startswith("init=default")  # named where no file is
    # TD3 on other learner choices than the rest of its table: said, naming the cells
    (default, orthogonal) = sorted(table["choices"], key=lambda c: c["choices"])
    assert default["choices"].startswith("init=default") and orthogonal["agents"] == ["td3"]
    assert set(default["agents"]) == {"delay-free SAC", "conservative-BPQL (random)"}
    assert "The cells are not all on one set of learner choices" in text
    assert first_table["choices"] is None  # Table 1's cells share theirs


def test_where_episodes_end_early_compares_lengths_and_the_normal_agents_loss(
        tmp_path, quick_bootstrap):
    suite, results = _fixture(tmp_path)
    falls_table = SUITE.replace("frames: 20000", "frames: 20000\n      suite: falls")
    suite.write_text(falls_table + """    - title: "no terminal steps"
      slug: cheetah
      env: HalfCheetah-v5
      frames: 20000
      max_delay: 5
      delay: uniform1-5
      agents: [normal_sac]
      experiments: [bench_cheetah]
    - title: "another delay"
      slug: small10
      suite: falls
      env: InvertedPendulum-v5
      frames: 20000
      max_delay: 10
      delay: uniform1-10
      agents: [normal_sac]
      experiments: [bench_small10]
  ends_early:
    agent: normal_sac
    against: conservative_bpql
    baseline: {env: HalfCheetah-v5, frames: 20000}
    tables: [small, small10]
""")
    falls = results / "falls"
    (results / "another_suite").rename(falls)  # the small table's runs, now in its suite
    for seed in range(3):
        _write(falls, _record("conservative_bpql", seed, [1.0, 2.0, 3.0, 900.0],
                              episodes=40 + seed))
        _write(falls, _record("normal_sac", seed, [1.0, 2.0, 3.0, 14.0 + 10 * seed],
                              episodes=400 + 100 * seed))
        _write(falls, _record("normal_sac", seed, [1.0, 2.0, 3.0, 30.0], delay="uniform1-10",
                              episodes=100))
        # HalfCheetah on other learner choices (Table 1's suite), and on the rows' (falls)
        orthogonal = {"init": "orthogonal"}
        for algo, final, root, config in (
                ("random", 0.0, "another_suite", None),
                ("sac", 1000.0, "another_suite", orthogonal),
                ("normal_sac", -1000.0, "another_suite", orthogonal),
                ("sac", 1000.0, "falls", None), ("normal_sac", 500.0 + seed, "falls", None),
                ("normal_sac10", 10.0, "falls", None),
                ("normal_sac10", 1000.0, "another_suite", orthogonal)):
            delay = {"normal_sac": "uniform1-5", "normal_sac10": "uniform1-10"}.get(algo, "none")
            _write(results / root, _record(
                algo.removesuffix("10"), seed, [0.0, 0.0, 0.0, final], env="HalfCheetah-v5",
                episodes=20, delay=delay, loss="none" if algo == "random" else "sac",
                config=config))
    found = report.build(suite, results, tmp_path / "out")["ends_early"]
    small, small10 = found["rows"]
    assert small["agent"]["episode_length"]["mean"] == pytest.approx(
        np.mean([20000 / 400, 20000 / 500, 20000 / 600]))
    assert small["against"]["episode_length"]["iqm"] == pytest.approx(
        scipy.stats.trim_mean([20000 / 40, 20000 / 41, 20000 / 42], 0.25))
    assert small["longer_episodes"]["p"] == 1.0  # every conservative episode run is longer
    # against HalfCheetah on the same choices (falls: 0.500..0.502, the random policy's from
    # Table 1's suite), not on others (-1.0); normal SAC on the small task: (14 + 10 k - 16)
    # / (1010 - 16), all below 0.5
    assert small["loses_more"]["p"] == 1.0 and small["loses_more"]["p_value"] == 0.1
    assert small["baseline_suite"] == "falls" and small["choices"].startswith("init=default")
    assert small["baseline_normalized"]["iqm"] == pytest.approx(0.501)  # the scores it beats
    # Δmax 10 against HalfCheetah under uniform {1..10} on the same choices (0.010), not
    # under the Δmax 5 row's delays (0.5) nor on other choices: below the small task's 0.014
    assert small10["loses_more"]["p"] == 0.0 and small10["loses_more"]["p_holm"] == 0.2
    assert small10["baseline_normalized"]["iqm"] == pytest.approx(0.010)
    assert small10["agent"]["episode_length"]["iqm"] == 200.0
    assert small10["against"]["episode_length"] is None and small10["longer_episodes"] is None
    text = (tmp_path / "out" / "BENCHMARKS.md").read_text()
    assert "## Where episodes end early" in text and "| InvertedPendulum-v5 | 10 | 20k |" in text
    assert "| 0.01 [0.01, 0.01] | 0.00 [0.00, 0.00], Holm p 0.200, not decided at 3 vs 3 " \
        "runs (`falls` suite) |" in text


def test_runs_that_ran_side_by_side_are_the_only_wall_clock_pairs():
    a = {"job": "a", "beside": ["b"], "started_at_frames": 0}
    b = {"job": "b", "beside": ["a"], "started_at_frames": 0}
    assert report.ran_together(a, b)
    assert not report.ran_together(a, {**b, "started_at_frames": 500})  # resumed
    assert not report.ran_together(a, {**b, "beside": ["a", "c"]})  # a third beside
    assert not report.ran_together(a, None) and not report.ran_together(None, None)


def test_the_committed_report_renders_from_its_json(tmp_path):
    found = json.loads((store.REPO / "BENCHMARKS.json").read_text())
    report.render(found, tmp_path)
    assert (tmp_path / "BENCHMARKS.md").read_text() == \
        (store.REPO / "BENCHMARKS.md").read_text()


# --- suites and the sweep ---------------------------------------------------------------------

def test_expansion_follows_hydra_basic_sweeper_order():
    combos = suites.expand("bench_table1_half_cheetah")
    assert len(combos) == 3 * 4
    assert combos[0] == ["experiment=bench_table1_half_cheetah", "seed=0", "algo=conservative_bpql"]
    assert combos[1][1:] == ["seed=0", "algo=conservative_sac"]
    assert combos[-1][1:] == ["seed=2", "algo=bpql"]


def test_every_suite_expands_to_distinct_valid_runs():
    for name in suites.suite_names():
        jobs = suites.suite_jobs(name)
        assert len({job.run_dir for job in jobs}) == len(jobs), name
        searchpath = suites.searchpath_overrides(suites.suite_path(name))
        for job in jobs[:: max(len(jobs) // 4, 1)]:
            validate(OmegaConf.to_container(suites.composed([*searchpath, *job.overrides]),
                                            resolve=True))


def test_a_block_can_bring_part_of_a_multirun_forward_and_a_later_one_takes_the_rest(tmp_path):
    path = tmp_path / "suite.yaml"
    path.write_text("blocks:\n  - [{experiment: bench_reference_inverted_pendulum, "
                    "only: {seed: [1], algo: sac}}]\n  - [bench_reference_inverted_pendulum]\n")
    (_, _, forward), (_, _, rest) = suites.load_suite(path)
    assert [job.name for job in forward] == [
        "experiment=bench_reference_inverted_pendulum seed=1 algo=sac"]
    assert len(rest) == 5 and forward[0].run_dir not in {job.run_dir for job in rest}


@pytest.mark.parametrize(("entry", "message"), [
    ("{experiment: bench_reference_inverted_pendulum, only: {lr: [1]}}", "only: lr is not swept"),
    ("{experiment: bench_reference_inverted_pendulum, only: {seed: [7]}}", "selects no job"),
    ("{experiment: bench_reference_inverted_pendulum, only: {seed: [0]}, x: 1}", "allowed:"),
])
def test_a_bad_suite_entry_is_refused_naming_it(tmp_path, entry, message):
    path = tmp_path / "suite.yaml"
    path.write_text(f"blocks:\n  - [{entry}]\n")
    with pytest.raises(suites.SuiteError, match=re.escape("suite.yaml, block 0")) as error:
        suites.load_suite(path)
    assert message in str(error.value)


def test_stacked_seeds_replace_the_seed_sweep_with_seed_lists(tmp_path):
    path = tmp_path / "suite.yaml"
    path.write_text("blocks:\n  - [{experiment: bench_table1_half_cheetah, "
                    "only: {algo: conservative_bpql}}]\n")
    ((name, _, jobs),) = suites.load_suite(path)
    units = suites.processes(jobs, 2)
    assert [[job.seed for job in unit] for unit in units] == [[0, 1], [2]]
    (multirun,) = sweep.multiruns(units, stacked=True)
    args = sweep.command(name, multirun, True, "local", 2)
    assert args[3:] == ["experiment=bench_table1_half_cheetah", "hydra/launcher=local",
                        "hydra.launcher.n_jobs=2", "~hydra.sweeper.params.seed",
                        "algo=conservative_bpql", "seeds=[0,1],[2]"]
    assert suites.processes(jobs, 1) == [[job] for job in jobs]
    _, _, vdpo = suites.entry_jobs("bench_vdpo_inverted_pendulum", 0, "here")
    assert all(len(unit) == 1 for unit in suites.processes(vdpo, 5))  # VDPO does not stack
    _, _, dcac = suites.entry_jobs("bench_dcac_inverted_pendulum", 0, "here")
    assert sorted(len(unit) for unit in suites.processes(dcac, 5)) == [3, 3]  # DC/AC does


def _launched(args: list[str]) -> set[frozenset[str]]:
    """The processes a multirun command line launches: the product of its swept values."""
    swept = [a for a in args[3:] if "=" in a and not a.startswith(("hydra", "experiment"))]
    choices = [[f"{key}={value}" for value in re.split(r",(?![^\[]*\])", values)]
               for key, values in (a.split("=", 1) for a in swept)]
    return {frozenset(combo) for combo in itertools.product(*choices)}


@pytest.mark.parametrize("stacked", [True, False])
@pytest.mark.parametrize("done", [set(), {0}, {5}, {0, 1, 2}, {1, 4, 6, 9, 11, 16},
                                  set(range(1, 18)), set(range(0, 18, 2))])
def test_the_multiruns_launch_exactly_the_runs_left(done, stacked):
    """bench_falls' Hopper cells (3 agents x 2 Δmax x 3 seeds) with some runs done: the
    commands launch every run left once and no run that is done."""
    _, _, jobs = suites.entry_jobs({"experiment": "bench_falls", "only": {
        "env": "hopper", "seed": [0, 1, 2]}}, 0, "here")
    assert len(jobs) == 18
    left = [job for i, job in enumerate(jobs) if i not in done]
    units = suites.processes(left, 2 if stacked else 1)
    groups = sweep.multiruns(units, stacked)
    assert sorted(map(id, (u for g in groups for u in g))) == sorted(map(id, units))
    launched = [_launched(sweep.command("bench_falls", group, stacked, "local", 2))
                for group in groups]
    want = {frozenset(f"{key}={value}" for key, value in
                      sweep.process_values(unit, stacked).items()) for unit in units}
    assert sum(map(len, launched)) == len(units)  # no process twice
    assert set().union(*launched) == want
    if not done:
        assert len(groups) == 1  # a full grid is one multirun


def _three_seeds(tmp_path: Path, with_result: int | None = None
                 ) -> tuple[Path, list[str], Path, list[suites.Job], Path | None]:
    """The tiny suite with seeds 0, 1 and 2: (suite, overrides, results folder, jobs, the
    result file of seed ``with_result``, already there and holding ``{"kept": true}``)."""
    suite, extra = _tiny_suite(tmp_path, "{seed: [0, 1, 2], algo: sac}")
    results = tmp_path / "results"
    jobs = [j for _, _, js in suites.load_suite(suite, extra) for j in js]
    kept = None
    if with_result is not None:
        job = jobs[with_result]
        kept = store.result_path(results, job.runs_root, job.run_dir)
        kept.parent.mkdir(parents=True)
        kept.write_text('{"kept": true}')
    return suite, extra, results, jobs, kept


@pytest.mark.parametrize("seeds_per_process", [1, 2])
def test_a_fresh_checkout_does_not_train_a_run_that_has_its_result_file(
        tmp_path, monkeypatch, seeds_per_process):
    """Seed 1's result file is there, its run folder is not (a fresh clone): the sweep
    trains seeds 0 and 2 only (two processes, or one of both stacked), and leaves seed 1's
    result file as it was."""
    suite, extra, results, jobs, kept = _three_seeds(tmp_path, with_result=1)
    # nothing else trains here (a sweep beside the tests would leave ``beside`` unknown)
    monkeypatch.setattr(sweep, "other_trainers", lambda own_group, proc: False)
    assert sweep.sweep(suite, results, "local", 2, seeds_per_process, extra) == 0
    assert [job.run_dir.exists() for job in jobs] == [True, False, True]
    assert json.loads(kept.read_text()) == {"kept": True}
    records = [r for r in store.load_results(results) if "summary" in r]
    assert sorted(r["summary"]["seed"] for r in records) == [0, 2]
    assert all(len(r["queue"]["process"]) == seeds_per_process for r in records)
    assert all(sorted(r["queue"]["beside"] + [r["queue"]["job"]]) == sorted(
        [jobs[0].name, jobs[2].name]) for r in records)


def _launched_runs(args: list[str]) -> set[frozenset[str]]:
    """The runs a multirun command line trains: its processes, a ``seeds=[...]`` list
    (one stacked process) read as one run a seed."""
    runs = set()
    for process in _launched(args):
        seeds = [o for o in process if o.startswith("seeds=")]
        rest = process - set(seeds)
        for seed in (re.findall(r"\d+", seeds[0]) if seeds else [None]):
            runs.add(rest | {f"seed={seed}"} if seed is not None else rest)
    return runs


@pytest.mark.parametrize("seeds_per_process", [1, 2])
def test_the_sweep_resumes_the_runs_it_stopped_part_way_before_it_starts_any(
        tmp_path, monkeypatch, seeds_per_process):
    """Walker2d's Δmax-10 seed 1 has a checkpoint, one entry later in the suite than
    Hopper's new runs: its process (with seed 0 where two seeds share one) is launched
    first, then the entries in order, and no run twice."""
    suite = tmp_path / "two.yaml"
    suite.write_text("blocks:\n" + "".join(
        f"  - [{{experiment: bench_falls, only: {{env: {env}, algo: normal_sac, "
        "seed: [0, 1, 2]}}]\n" for env in ("hopper", "walker2d")))
    extra = [f"runs_root={tmp_path / 'runs'}"]
    results = tmp_path / "results"
    jobs = {frozenset(job.overrides[1:]): job
            for _, _, entry in suites.load_suite(suite, extra) for job in entry}
    walker_10 = {seed: jobs[frozenset({f"seed={seed}", "env=walker2d", "delay.high=10",
                                       "algo=normal_sac"})] for seed in (0, 1, 2)}
    stopped = walker_10[1]
    stopped.run_dir.mkdir(parents=True)
    (stopped.run_dir / "checkpoint.pt").write_bytes(b"")
    launched = []

    def run_multirun(args, log, while_running=lambda: None):
        runs = [jobs[combo - {extra[0]}] for combo in _launched_runs(args)]
        launched.append({job.run_dir for job in runs})
        for job in runs:  # what training them leaves: their result files
            path = store.result_path(results, job.runs_root, job.run_dir)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("{}")
        return 0

    monkeypatch.setattr(sweep, "run_multirun", run_multirun)
    assert sweep.sweep(suite, results, "local", 2, seeds_per_process, extra) == 0
    by_env = {env: {job.run_dir for job in jobs.values() if f"env={env}" in job.overrides}
              for env in ("hopper", "walker2d")}
    first = {stopped.run_dir} if seeds_per_process == 1 else {walker_10[0].run_dir,
                                                               stopped.run_dir}
    assert launched[:2] == [first, by_env["hopper"]]
    rest = launched[2:]  # Walker2d's others: not one product, so more than one multirun
    assert set().union(*rest) == by_env["walker2d"] - first
    assert sum(map(len, launched)) == len(jobs)


@pytest.mark.parametrize("value", ["0", "two", "true", "[5]"])
def test_a_bad_seeds_per_process_is_refused_naming_it(tmp_path, value):
    path = tmp_path / "suite.yaml"
    path.write_text(f"seeds_per_process: {value}\n"
                    "blocks:\n  - [bench_reference_inverted_pendulum]\n")
    with pytest.raises(suites.SuiteError, match=r"suite.yaml: seeds_per_process: got .*; "
                                                r"allowed: an integer >= 1"):
        suites.load_suite(path)


def test_a_checkpoint_without_its_progress_file_still_counts_its_frames(tmp_path):
    """A process stopped between writing its checkpoint and its progress file: the frames
    are the checkpoint's, not 0 (a resume is never recorded as a start from nothing)."""
    import torch

    suite, extra = _tiny_suite(tmp_path, "{seed: [0], algo: sac}")
    (job,) = [j for _, _, jobs in suites.load_suite(suite, extra) for j in jobs]
    assert job.run_dir.is_relative_to(tmp_path)
    job.run_dir.mkdir(parents=True)
    assert suites.frames_done(job) == 0
    torch.save({"frames": 300, "updates": 1}, job.run_dir / "checkpoint.pt")
    assert suites.frames_done(job) == 300  # no progress file yet
    (job.run_dir / "progress.json").write_text(json.dumps({"frames": 300}))
    assert suites.frames_done(job) == 300
    time.sleep(0.01)
    torch.save({"frames": 400, "updates": 2}, job.run_dir / "checkpoint.pt")
    assert suites.frames_done(job) == 400  # the progress file is older than the checkpoint
    (job.run_dir / "checkpoint.pt").write_bytes(b"")
    assert suites.frames_done(job) is None  # a checkpoint that tells nothing: not 0


def test_a_runs_speed_is_the_median_of_its_stretches_so_a_pause_does_not_set_it():
    evaluations = [{"frames": 5000 * k, "wall_clock": w}
                   for k, w in enumerate([100.0, 200.0, 3800.0, 3900.0, 4000.0], start=1)]
    summary = {"frames": 25000, "wall_clock_s": 4000.0, "evaluations": evaluations}
    assert store.run_rate(summary) == 50.0  # 5000 steps a 100 s, one stretch paused an hour
    assert summary["frames"] / summary["wall_clock_s"] == 6.25  # what the whole run reads
    del evaluations[2]["wall_clock"]  # an older record: the whole run's
    assert store.run_rate(summary) == 6.25
    assert store.run_rate({**summary, "wall_clock_s": 0.0, "evaluations": []}) is None


def test_the_runs_left_are_costed_as_the_sweep_stacks_them(tmp_path, monkeypatch):
    monkeypatch.setattr(suites, "frames_done", lambda job: 0)  # whatever this checkout ran
    path = tmp_path / "stacked.yaml"
    blocks = ("blocks:\n  - [{experiment: bench_table1_half_cheetah, only: {algo: "
              "conservative_bpql}}]\n  - [{experiment: bench_vdpo_half_cheetah, "
              "only: {seed: [0, 1], algo: vdpo}}]\n")
    path.write_text("seeds_per_process: 2\n" + blocks)
    results = tmp_path / "results"
    (bpql, vdpo) = report.remaining_section(path, results)["experiments"]
    assert (bpql["runs"], bpql["processes"], bpql["seeds_per_process"]) == (3, 2, 2)
    assert (vdpo["runs"], vdpo["processes"], vdpo["seeds_per_process"]) == (2, 2, 1)
    rate = suites.DEFAULT_RATE["learning"]  # nothing measured: the seeds one after the other
    assert bpql["core_hours"] == pytest.approx(
        ((1.1 * 100_000 / (rate / 2) + 30) + (1.1 * 100_000 / rate + 30)) / 3600)
    path.write_text(blocks)  # no seeds_per_process: one seed a process
    (bpql, _) = report.remaining_section(path, results)["experiments"]
    assert (bpql["processes"], bpql["seeds_per_process"]) == (3, 1)


def test_result_files_are_committable_and_run_folders_are_not():
    import shutil

    if shutil.which("git") is None or not (store.REPO / ".git").exists():
        pytest.skip("not a git checkout")
    job = suites.suite_jobs("cpu_scale")[0]
    result = store.result_path(store.RESULTS / "cpu_scale", job.runs_root, job.run_dir)

    def ignored(path: Path) -> bool:
        command = ["git", "check-ignore", "-q", "--no-index", str(path)]
        return subprocess.run(command, cwd=store.REPO, check=False).returncode == 0

    assert not ignored(result), f"{result} is git-ignored: results would never be committed"
    assert ignored(job.run_dir / "checkpoint.pt")


def test_an_unfinished_run_is_never_exported(tmp_path):
    run_dir = tmp_path / "runs" / "sac" / "x" / "none" / "seed0"
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text("{}")
    (run_dir / "summary.json").write_text(json.dumps({"finished": False}))
    with pytest.raises(ValueError, match="has not finished"):
        store.export_run(run_dir, tmp_path / "out.json", "e")
    assert not (tmp_path / "out.json").exists()


TINY = ["total_frames=100", "frames_per_batch=50", "init_random_frames=50", "update_after=50",
        "batch_size=16", "eval_every=100", "eval_episodes=1", "checkpoint_every=50",
        "hidden=[8]", "logger=none"]


def _tiny_suite(tmp_path: Path, only: str) -> tuple[Path, list[str]]:
    path = tmp_path / "tiny.yaml"
    path.write_text(f"blocks:\n  - [{{experiment: bench_reference_inverted_pendulum, "
                    f"only: {only}}}]\n")
    return path, [*TINY, f"runs_root={tmp_path / 'runs'}"]


@pytest.mark.parametrize(("override", "said"), [
    ("seed=7", "the overrides seed are set by bench_reference_inverted_pendulum's own sweep"),
    ("experiment=bench_falls", "the overrides experiment are set by"),
    ("+algo=sac", "the overrides algo are set by")])
def test_an_override_of_a_key_the_suite_sweeps_is_refused(override, said, tmp_path):
    """Every job would otherwise write one run folder, or run another experiment."""
    suite, extra = _tiny_suite(tmp_path, "{seed: [0, 1]}")
    with pytest.raises(suites.SuiteError, match=re.escape(said)):
        suites.load_suite(suite, [*extra, override])


def test_an_only_that_is_not_a_mapping_is_refused_naming_it(tmp_path):
    suite, extra = _tiny_suite(tmp_path, "5")
    with pytest.raises(suites.SuiteError, match=r"block 0: only: got 5; allowed: a mapping"):
        suites.load_suite(suite, extra)


def test_the_sweep_runs_a_multirun_stacks_seeds_exports_and_skips_finished_runs(
        tmp_path, capsys):
    suite, extra = _tiny_suite(tmp_path, "{seed: [0, 1], algo: sac}")
    results = tmp_path / "results"
    assert sweep.sweep(suite, results, "local", 1, 2, extra) == 0
    records = store.load_results(results)
    assert sorted(r["summary"]["seed"] for r in records) == [0, 1]
    for record in records:
        assert record["summary"]["finished"] and record["summary"]["process_seeds"] == [0, 1]
        assert len(record["queue"]["process"]) == 2 and record["queue"]["started_at_frames"] == 0
    assert "running" in capsys.readouterr().out
    assert sweep.sweep(suite, results, "local", 1, 2, extra) == 0
    assert "running" not in capsys.readouterr().out  # nothing left: no multirun launched


def test_a_run_becomes_its_result_file_while_its_multirun_goes_on(tmp_path, monkeypatch):
    """One process at a time: seed 0's result file, with its queue record, is written
    before seed 1's run finishes, not when the multirun ends."""
    monkeypatch.setattr(sweep, "EXPORT_EVERY_S", 0.1)
    suite, extra = _tiny_suite(tmp_path, "{seed: [0, 1], algo: sac}")
    results = tmp_path / "results"
    assert sweep.sweep(suite, results, "local", 1, 1, extra) == 0
    (job0, job1) = [j for _, _, jobs in suites.load_suite(suite, extra) for j in jobs]
    exported = store.result_path(results, job0.runs_root, job0.run_dir)
    assert exported.stat().st_mtime < (job1.run_dir / "summary.json").stat().st_mtime
    record = json.loads(exported.read_text())
    assert record["queue"]["process"] == [job0.name] and record["queue"]["started_at_frames"] == 0


def test_a_training_process_outside_the_multirun_leaves_beside_unknown(tmp_path):
    """Another process with ``train.py`` on its command line runs while the sweep trains
    seeds 0 and 1 side by side: they did not run beside each other alone, so neither record
    names a ``beside``."""
    suite, extra = _tiny_suite(tmp_path, "{seed: [0, 1], algo: sac}")
    results = tmp_path / "results"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)",
                              "recipes/train.py"], start_new_session=True)
    try:
        assert sweep.sweep(suite, results, "local", 2, 1, extra) == 0
    finally:
        other.kill()
        other.wait()
    records = {r["summary"]["seed"]: r for r in store.load_results(results)}
    assert sorted(records) == [0, 1]
    assert [records[seed]["queue"]["beside"] for seed in (0, 1)] == [None, None]


def _fake_proc(root: Path, processes: dict[int, tuple[list[str], int]]) -> Path:
    """A ``/proc`` with each pid's ``cmdline`` (NUL-separated) and ``stat`` (its group)."""
    for pid, (argv, group) in processes.items():
        (root / str(pid)).mkdir(parents=True)
        (root / str(pid) / "cmdline").write_bytes(b"\0".join(a.encode() for a in argv) + b"\0")
        (root / str(pid) / "stat").write_text(f"{pid} (py thon) S 1 {group} {group} 0 -1\n")
    (root / "self").mkdir(exist_ok=True)
    return root


def test_other_trainers_are_the_train_processes_outside_the_multiruns_group(tmp_path):
    proc = _fake_proc(tmp_path / "proc", {
        10: (["python", "recipes/train.py", "-m"], 10),            # the multirun
        11: (["python", "-m", "joblib.externals.loky"], 10),       # its worker
        20: (["python", "benchmarks/learning/report.py"], 20)})    # no training
    assert not sweep.other_trainers(10, proc)
    assert sweep.other_trainers(None, proc)  # before launch, the multirun is someone else's
    _fake_proc(proc, {30: (["/usr/bin/python3", "/x/recipes/train.py", "seed=3"], 30)})
    assert sweep.other_trainers(10, proc)
    assert sweep.other_trainers(10, tmp_path / "missing")  # cannot tell: not known
    queue = {"a": {"job": "a", "beside": ["b"]}, "b": {"job": "b", "beside": ["a"]}}
    sweep.watch_neighbours(queue, 30, proc)  # pid 30 is its own; pid 10 is another's
    assert [entry["beside"] for entry in queue.values()] == [None, None]


def test_the_list_counts_a_run_training_elsewhere_apart_from_the_done_ones(
        tmp_path, capsys, monkeypatch):
    """Seed 0 has its result file, seed 1 is held by another trainer, seed 2 is new."""
    monkeypatch.setattr(sweep, "measured_rates", lambda results_root: {})
    suite, extra, results, jobs, _ = _three_seeds(tmp_path, with_result=0)
    with hold_run_lock(jobs[1].run_dir):
        sweep.list_jobs(suite, results, 2, 1, extra)
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("bench_reference_inverted_pendulum seed=0,1,2 algo=sac: 1 of 3 done, "
                             "1 training in another process; ")
    assert [line.split()[0] for line in out[1:4]] == ["done", "running", "new"]


@pytest.mark.parametrize(("seeds_per_process", "parallel", "hours"), [
    (1, 2, 1.5), (1, 1, 3.0), (3, 2, 3.0), (2, 2, 2.0)])
def test_the_lists_time_left_is_no_sooner_than_its_longest_process(
        seeds_per_process, parallel, hours, tmp_path, capsys, monkeypatch):
    """Three runs of an hour each as a process alone, and a process of k seeds k hours:
    three processes two at a time take 1.5 h by the sum, one process of three 3 h."""
    monkeypatch.setattr(sweep, "measured_rates", lambda results_root: {})
    monkeypatch.setattr(sweep, "estimate_s", lambda unit, rates: 3600.0 * len(unit))
    suite, extra, results, _, _ = _three_seeds(tmp_path)
    sweep.list_jobs(suite, results, parallel, seeds_per_process, extra)
    out = capsys.readouterr().out.splitlines()
    processes = -(-3 // seeds_per_process)
    assert out[0].endswith(f"~3.0 process-hours left in {processes} "
                           f"process{'es' if processes > 1 else ''}")
    assert out[-1] == (f"about {hours:.1f} h left at up to {parallel} "
                       f"process{'es' if parallel > 1 else ''} at once")


def _alive_with(text: str) -> list[str]:
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            line = cmdline.read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in line and "pytest" not in line:
            found.append(line)
    return found


def test_killing_the_sweep_stops_its_multirun_and_a_rerun_resumes_it(tmp_path):
    suite, extra = _tiny_suite(tmp_path, "{seed: [0], algo: sac}")
    extra = [o for o in extra if not o.startswith(("total_frames", "checkpoint_every",
                                                   "eval_every"))]
    extra += ["total_frames=3000", "checkpoint_every=100", "eval_every=1000"]
    results = tmp_path / "results"
    here = str(Path(sweep.__file__).parent)
    code = (f"import sys, pathlib; sys.path.insert(0, {here!r}); import sweep; "
            f"sys.exit(sweep.sweep(pathlib.Path({str(suite)!r}), "
            f"pathlib.Path({str(results)!r}), 'local', 1, 1, {extra!r}))")
    queue = subprocess.Popen([sys.executable, "-c", code])
    (job,) = [j for _, _, jobs in suites.load_suite(suite, extra) for j in jobs]
    checkpoint = job.run_dir / "checkpoint.pt"
    deadline = time.monotonic() + 180
    while not checkpoint.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert checkpoint.exists(), "the job never checkpointed"
    queue.send_signal(signal.SIGTERM)
    assert queue.wait(timeout=90) == 143
    time.sleep(1.0)
    assert not _alive_with(str(tmp_path / "runs")), "a job outlived its sweep"
    assert not store.load_results(results) and store.finished_summary(job.run_dir) is None
    assert sweep.sweep(suite, results, "local", 1, 1, extra) == 0
    (record,) = store.load_results(results)
    assert record["summary"]["frames"] == 3000 and record["queue"]["started_at_frames"] > 0


def _config(job: suites.Job) -> dict:
    return OmegaConf.to_container(suites._compose(job.overrides), resolve=True)


def test_each_ablation_variant_is_the_config_its_name_says_and_has_its_own_run_folder():
    jobs = suites.suite_jobs("sample_efficiency")
    assert len(jobs) == 15 and len({job.run_dir for job in jobs}) == 15
    expected = {
        "today": ("default", 0.2, "log_alpha", "joint"),
        "orthogonal": ("orthogonal", 0.2, "log_alpha", "joint"),
        "temperature": ("default", 1.0, "alpha", "joint"),
        "orthogonal_temperature": ("orthogonal", 1.0, "alpha", "joint"),
        "authors": ("orthogonal", 1.0, "alpha", "sequential"),
    }
    for job in jobs:
        cfg = _config(job)
        validate(cfg)
        assert tuple(cfg[key] for key in LEARNED_CHOICES) == expected[cfg["variant"]]
        assert cfg["fixed_alpha"] is False
        assert (cfg["algo"]["name"], cfg["env"]["id"], cfg["delay"]["name"]) == (
            "bpql", "HalfCheetah-v5", "constant5")
        assert job.run_dir.parts[-5] == cfg["variant"]
    assert set(suites.report_spec("cpu_scale")["ablation"]["variants"]) == set(expected)


#: the learner choices that set how the temperature is learned, not whether (fixed_alpha)
LEARNED_CHOICES = [key for key in tidy.CHOICES if key != "fixed_alpha"]


def test_the_rerun_and_early_return_suites_run_on_train_yamls_learner_defaults():
    defaults = OmegaConf.to_container(suites._compose([]), resolve=True)
    for name, count, frames in (("defaults_rerun", 15, 100_000), ("early_return", 10, 60_000)):
        jobs = suites.suite_jobs(name)
        assert len(jobs) == count
        for job in jobs:
            cfg = _config(job)
            assert tuple(cfg[key] for key in tidy.CHOICES) == tuple(
                defaults[key] for key in tidy.CHOICES)
            assert cfg["total_frames"] == frames and cfg["hidden"] == [256, 256]
            assert name in str(job.run_dir)
    assert [job.seed for job in suites.suite_jobs("early_return")] == list(range(10))


def test_the_cpu_scale_suite_stays_on_the_learner_choices_its_runs_were_made_with():
    """Its finished runs used the paper's Table 4 choices; a job still to run must match."""
    jobs = suites.suite_jobs("cpu_scale")
    for job in jobs[:: max(len(jobs) // 12, 1)]:
        assert tuple(_config(job)[key] for key in LEARNED_CHOICES) == (
            "default", 0.2, "log_alpha", "joint")
